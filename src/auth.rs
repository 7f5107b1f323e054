//! Who may do what (docs/API.md): roles, principals, and API token secrets. A secret is 256 random bits from
//! the operating system, shown once and stored only as its SHA-256; a presented secret is hashed and looked up,
//! and the hashes are compared in constant time. No secret is ever logged or put in an error: [`Secret`]'s
//! `Debug` is redacted.

use serde::Serialize;
use sha2::{Digest, Sha256};
use subtle::ConstantTimeEq;

/// The principal of `--auth none`: every request is this one admin, and jobs made without auth are its.
pub const ANONYMOUS: &str = "anonymous";

/// Where every token secret starts, so a leaked one is recognisable (e.g. by secret scanners).
pub const SECRET_PREFIX: &str = "gq_";

/// How `gearuq serve` authenticates requests.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum AuthMode {
    /// `Authorization: Bearer TOKEN` on every `/v1` route and `/metrics` (tokens from `gearuq token create`).
    Token,
    /// No authentication: every request is one anonymous admin (loopback only, unless `--allow-anonymous`).
    None,
}

/// What a principal's token lets it do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// Reads its principal's jobs and results.
    Reader,
    /// Also submits, cancels and deletes them.
    Submitter,
    /// Every job of every principal, and `/metrics`.
    Admin,
}

impl Role {
    /// The role's stored and API name.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Reader => "reader",
            Role::Submitter => "submitter",
            Role::Admin => "admin",
        }
    }

    /// Parses a stored name.
    pub fn parse(s: &str) -> Option<Role> {
        [Role::Reader, Role::Submitter, Role::Admin].into_iter().find(|r| r.as_str() == s)
    }

    /// Whether the role may submit, cancel and delete (its own jobs, or any for an admin).
    pub fn may_write(self) -> bool {
        self >= Role::Submitter
    }
}

/// Who a request acts for: a token's name and role (`anonymous` admin under `--auth none`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Principal {
    /// The principal's name: the owner of the jobs it submits.
    pub name: String,
    /// What its token allows.
    pub role: Role,
}

impl Principal {
    /// The one principal of `--auth none`.
    pub fn anonymous() -> Principal {
        Principal { name: ANONYMOUS.to_string(), role: Role::Admin }
    }

    /// Whether this principal sees the jobs of `owner`: its own, or every job for an admin.
    pub fn sees(&self, owner: &str) -> bool {
        self.role == Role::Admin || self.name == owner
    }

    /// The owner a job list is limited to: none for an admin, else this principal.
    pub fn list_owner(&self) -> Option<String> {
        (self.role != Role::Admin).then(|| self.name.clone())
    }
}

/// Whether `name` may name a principal: 1 to 64 ASCII letters, digits, `.`, `_`, `-` or `@` (no space: the
/// store joins a principal and an idempotency key with one).
pub fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 64
        && name.bytes().all(|b| b.is_ascii_alphanumeric() || matches!(b, b'.' | b'_' | b'-' | b'@'))
}

/// A token secret. Its `Debug` shows nothing of it, so it cannot reach a log by accident.
#[derive(Clone)]
pub struct Secret(String);

impl std::fmt::Debug for Secret {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Secret(<redacted>)")
    }
}

impl Secret {
    /// A fresh secret: `gq_` and 256 bits from the operating system's random source, in hex.
    pub fn generate() -> Result<Secret, getrandom::Error> {
        let mut bits = [0u8; 32];
        getrandom::fill(&mut bits)?;
        Ok(Secret(format!("{SECRET_PREFIX}{}", hex::encode(bits))))
    }

    /// A presented secret.
    pub fn presented(text: &str) -> Secret {
        Secret(text.to_string())
    }

    /// The secret's text, to show once.
    pub fn expose(&self) -> &str {
        &self.0
    }

    /// The hash the store keeps and looks the token up by (hex SHA-256).
    pub fn hash(&self) -> String {
        hex::encode(Sha256::digest(self.0.as_bytes()))
    }
}

/// Whether two token hashes are the same, in time that does not depend on where they differ.
pub fn hashes_match(a: &str, b: &str) -> bool {
    a.len() == b.len() && bool::from(a.as_bytes().ct_eq(b.as_bytes()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_secret_has_256_random_bits_and_its_debug_shows_none() {
        let (a, b) = (Secret::generate().unwrap(), Secret::generate().unwrap());
        assert_eq!(a.expose().len(), SECRET_PREFIX.len() + 64);
        assert_ne!(a.expose(), b.expose());
        assert_eq!(format!("{a:?}"), "Secret(<redacted>)");
        assert!(hashes_match(&a.hash(), &Secret::presented(a.expose()).hash()));
        assert!(!hashes_match(&a.hash(), &b.hash()));
    }

    #[test]
    fn names_are_plain() {
        assert!(valid_name("alice@lab-1.x_y"));
        assert!(!valid_name(""));
        assert!(!valid_name("a b"));
        assert!(!valid_name(&"a".repeat(65)));
    }
}
