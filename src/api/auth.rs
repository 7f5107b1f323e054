//! Authentication and authorization of `serve --auth token` (docs/API.md, "Who may do what").
//!
//! [`require`] is the middleware on every `/v1` route and `/metrics`: it authenticates the request and puts
//! its [`Principal`] in the request's extensions. Handlers take `principal: Principal` (its extractor reads
//! that extension, or authenticates the request itself on a route outside the middleware, e.g. UM-Bridge's).
//! A token comes as `Authorization: Bearer TOKEN` or as the password of HTTP Basic auth
//! (`Authorization: Basic base64(ANY:TOKEN)`, for clients that can only put credentials in a URL).
//!
//! The secret is only ever hashed: no message, log line or span names it. Failed authentications are
//! counted per client address ([`FailureLimiter`]); past the limit, that address gets 429 without a lookup.

use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use axum::extract::{ConnectInfo, FromRequestParts, Request, State};
use axum::http::header::AUTHORIZATION;
use axum::http::request::Parts;
use axum::http::HeaderMap;
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use base64::Engine as _;
use uuid::Uuid;

use super::error::ApiError;
use super::AppState;
use crate::auth::{hashes_match, AuthMode, Principal, Role, Secret};
use crate::store::Job;

/// The window of [`FailureLimiter`].
const WINDOW: Duration = Duration::from_secs(60);
/// Addresses remembered before expired windows are swept.
const SWEEP_AT: usize = 4096;

/// How requests are authenticated, and the failure count of each client address.
pub struct Gate {
    /// `token` or `none`.
    pub mode: AuthMode,
    /// Failed authentications per client address.
    pub failures: FailureLimiter,
}

impl Gate {
    /// A gate of `mode` allowing `failures_per_minute` failed authentications per address.
    pub fn new(mode: AuthMode, failures_per_minute: u32) -> Gate {
        Gate { mode, failures: FailureLimiter::new(failures_per_minute) }
    }
}

/// Failed authentications per client address in fixed one-minute windows: past `limit` in a window, the
/// address is refused (without a database lookup) until the window ends. Other addresses are not affected.
pub struct FailureLimiter {
    limit: u32,
    windows: Mutex<HashMap<IpAddr, (Instant, u32)>>,
}

impl FailureLimiter {
    /// A limiter of `limit` failures per minute and address (at least one).
    pub fn new(limit: u32) -> FailureLimiter {
        FailureLimiter { limit: limit.max(1), windows: Mutex::new(HashMap::new()) }
    }

    /// Seconds until `ip` may try again, when it is over its limit.
    pub fn blocked(&self, ip: IpAddr) -> Option<u64> {
        let windows = self.windows.lock().unwrap_or_else(|e| e.into_inner());
        let (start, count) = windows.get(&ip)?;
        let left = WINDOW.checked_sub(start.elapsed())?;
        (*count >= self.limit).then(|| left.as_secs().max(1))
    }

    /// Counts a failure of `ip`.
    pub fn record(&self, ip: IpAddr) {
        let mut windows = self.windows.lock().unwrap_or_else(|e| e.into_inner());
        if windows.len() >= SWEEP_AT {
            windows.retain(|_, (start, _)| start.elapsed() < WINDOW);
        }
        let entry = windows.entry(ip).or_insert((Instant::now(), 0));
        if entry.0.elapsed() >= WINDOW {
            *entry = (Instant::now(), 0);
        }
        entry.1 = entry.1.saturating_add(1);
    }
}

/// The middleware of the authenticated routes: the request's principal into its extensions, or the refusal.
pub async fn require(State(state): State<AppState>, mut req: Request, next: Next) -> Response {
    let peer = req.extensions().get::<ConnectInfo<SocketAddr>>().map(|c| c.0.ip());
    match authenticate(&state, req.headers(), peer).await {
        Ok(principal) => {
            req.extensions_mut().insert(principal);
            next.run(req).await
        }
        Err(refusal) => refusal.into_response(),
    }
}

impl FromRequestParts<AppState> for Principal {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, Self::Rejection> {
        if let Some(principal) = parts.extensions.get::<Principal>() {
            return Ok(principal.clone());
        }
        let peer = parts.extensions.get::<ConnectInfo<SocketAddr>>().map(|c| c.0.ip());
        authenticate(state, &parts.headers, peer).await
    }
}

/// Who the request with `headers` from `peer` acts for: the anonymous admin under `--auth none`, else its
/// token's principal; 401 for no, a malformed, an unknown, a revoked or an expired token (counted against
/// `peer`), 429 while `peer` is over its failure limit.
pub async fn authenticate(state: &AppState, headers: &HeaderMap, peer: Option<IpAddr>) -> Result<Principal, ApiError> {
    if state.auth.mode == AuthMode::None {
        return Ok(Principal::anonymous());
    }
    if let Some(retry_after) = peer.and_then(|ip| state.auth.failures.blocked(ip)) {
        return Err(ApiError::AuthRateLimited { retry_after });
    }
    let outcome = check_token(state, headers).await;
    if let (Err(ApiError::Unauthorized(_)), Some(ip)) = (&outcome, peer) {
        state.auth.failures.record(ip);
    }
    outcome
}

async fn check_token(state: &AppState, headers: &HeaderMap) -> Result<Principal, ApiError> {
    let hash = presented_secret(headers)?.hash();
    let token = state.store.find_token(&hash).await?;
    let token =
        token.filter(|t| hashes_match(&t.hash, &hash)).ok_or(ApiError::Unauthorized("the token is not known"))?;
    if token.revoked_at.is_some() {
        return Err(ApiError::Unauthorized("the token was revoked"));
    }
    if !token.is_live(chrono::Utc::now()) {
        return Err(ApiError::Unauthorized("the token expired"));
    }
    Ok(Principal { name: token.name, role: token.role })
}

/// The secret of `Authorization: Bearer TOKEN` or `Authorization: Basic base64(ANY:TOKEN)`.
fn presented_secret(headers: &HeaderMap) -> Result<Secret, ApiError> {
    const MALFORMED: ApiError = ApiError::Unauthorized(
        "the Authorization header must be `Bearer TOKEN` (or Basic auth with the token as password)",
    );
    let Some(value) = headers.get(AUTHORIZATION) else {
        return Err(ApiError::Unauthorized("this route needs a token: `Authorization: Bearer TOKEN`"));
    };
    let value = value.to_str().map_err(|_| MALFORMED)?.trim();
    let (scheme, rest) = value.split_once(' ').ok_or(MALFORMED)?;
    let rest = rest.trim();
    let secret = if scheme.eq_ignore_ascii_case("bearer") {
        rest.to_string()
    } else if scheme.eq_ignore_ascii_case("basic") {
        let decoded = base64::engine::general_purpose::STANDARD.decode(rest).map_err(|_| MALFORMED)?;
        let pair = String::from_utf8(decoded).map_err(|_| MALFORMED)?;
        pair.split_once(':').ok_or(MALFORMED)?.1.to_string()
    } else {
        return Err(MALFORMED);
    };
    if secret.is_empty() || !secret.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(MALFORMED);
    }
    Ok(Secret::presented(&secret))
}

/// The job `id` as `principal` may see it: 404 (as for no job at all) when it is another principal's and
/// `principal` is no admin.
pub async fn visible_job(state: &AppState, principal: &Principal, id: Uuid) -> Result<Job, ApiError> {
    let job = state.store.get(id).await?;
    job.filter(|j| principal.sees(&j.owner)).ok_or_else(|| ApiError::NotFound(format!("no job has the id {id}")))
}

/// 403 unless `principal`'s role may submit, cancel and delete.
pub fn require_write(principal: &Principal, what: &str) -> Result<(), ApiError> {
    if principal.role.may_write() {
        return Ok(());
    }
    Err(ApiError::Forbidden(format!("a {} token may not {what}; it needs the submitter role", principal.role.as_str())))
}

/// 403 unless `principal` is an admin.
pub fn require_admin(principal: &Principal, what: &str) -> Result<(), ApiError> {
    if principal.role == Role::Admin {
        return Ok(());
    }
    Err(ApiError::Forbidden(format!("only an admin token may {what}")))
}
