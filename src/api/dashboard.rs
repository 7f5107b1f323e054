//! The browser dashboard: `GET /` (the page) and `GET /assets/{file}`.
//!
//! Every asset is embedded in the binary at compile time from `web/dist/` (built from `web/src/` with
//! esbuild, see `web/README.md`, and committed, so a Rust build never needs npm) and from `examples/`.
//! Nothing is fetched from the network at run time.
//!
//! Caching: the page is served with `Cache-Control: no-cache` and names its assets with a `?v=` content
//! hash, so an asset requested with the current hash is `immutable`; any other request of an asset is
//! revalidated through its `ETag`.

use std::sync::OnceLock;

use axum::{
    extract::{Path, Query},
    http::{header, HeaderMap, HeaderValue, StatusCode},
    response::{IntoResponse, Response},
    routing::get,
    Router,
};
use serde::Deserialize;

/// The page, with `{{v}}` standing for the assets' version.
const INDEX_HTML: &str = include_str!("../../web/dist/index.html");

/// The example job specs offered by the submit form, in the order of the form's list.
const EXAMPLES: &[(&str, &str)] = &[
    ("quick", include_str!("../../examples/quick.json")),
    ("paper-sigma02", include_str!("../../examples/paper-sigma02.json")),
    ("paper-sigma05", include_str!("../../examples/paper-sigma05.json")),
    ("paper-sigma10", include_str!("../../examples/paper-sigma10.json")),
    ("two-parameters", include_str!("../../examples/two-parameters.json")),
    ("sampling", include_str!("../../examples/sampling.json")),
    ("speed-sweep", include_str!("../../examples/speed-sweep.json")),
    ("backlash-sweep", include_str!("../../examples/backlash-sweep.json")),
];

/// One embedded asset.
struct Asset {
    name: &'static str,
    content_type: &'static str,
    body: &'static [u8],
}

/// The assets under `/assets/`, besides the generated `examples.json`.
const ASSETS: &[Asset] = &[
    Asset {
        name: "app.js",
        content_type: "text/javascript; charset=utf-8",
        body: include_bytes!("../../web/dist/app.js"),
    },
    Asset { name: "app.css", content_type: "text/css; charset=utf-8", body: include_bytes!("../../web/dist/app.css") },
    Asset { name: "favicon.svg", content_type: "image/svg+xml", body: include_bytes!("../../web/dist/favicon.svg") },
];

/// The dashboard's routes; merge them into the service's router.
pub fn router<S: Clone + Send + Sync + 'static>() -> Router<S> {
    Router::new().route("/", get(index)).route("/assets/{file}", get(asset))
}

/// FNV-1a, 64 bit: a stable content hash for `ETag`s and the `?v=` version.
fn fnv1a(bytes: &[u8], mut hash: u64) -> u64 {
    for b in bytes {
        hash ^= u64::from(*b);
        hash = hash.wrapping_mul(0x0100_0000_01b3);
    }
    hash
}

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// `examples.json`: `{"examples": [{"name": ..., "text": "<the file as written>"}, ...]}`, built once from the
/// embedded files (the text is kept verbatim so the editor shows each example with its own layout).
fn examples_json() -> &'static [u8] {
    static JSON: OnceLock<Vec<u8>> = OnceLock::new();
    JSON.get_or_init(|| {
        let examples: Vec<serde_json::Value> =
            EXAMPLES.iter().map(|(name, text)| serde_json::json!({ "name": name, "text": text })).collect();
        serde_json::to_vec(&serde_json::json!({ "examples": examples })).unwrap_or_default()
    })
}

/// Body, content type and ETag of an asset by file name.
fn lookup(name: &str) -> Option<(&'static [u8], &'static str, &'static str)> {
    static ETAGS: OnceLock<Vec<String>> = OnceLock::new();
    let etags = ETAGS.get_or_init(|| {
        ASSETS
            .iter()
            .map(|a| a.body)
            .chain(std::iter::once(examples_json()))
            .map(|body| format!("\"{:016x}\"", fnv1a(body, FNV_OFFSET)))
            .collect()
    });
    if name == "examples.json" {
        return Some((examples_json(), "application/json", &etags[ASSETS.len()]));
    }
    ASSETS.iter().zip(etags).find(|(a, _)| a.name == name).map(|(a, etag)| (a.body, a.content_type, etag.as_str()))
}

/// The assets' version: a hash over all of them.
fn version() -> &'static str {
    static VERSION: OnceLock<String> = OnceLock::new();
    VERSION.get_or_init(|| {
        let hash = ASSETS
            .iter()
            .map(|a| a.body)
            .chain(std::iter::once(examples_json()))
            .fold(FNV_OFFSET, |h, body| fnv1a(body, h));
        format!("{:012x}", hash & 0xffff_ffff_ffff)
    })
}

fn index_html() -> &'static str {
    static HTML: OnceLock<String> = OnceLock::new();
    HTML.get_or_init(|| INDEX_HTML.replace("{{v}}", version()))
}

async fn index() -> Response {
    (
        [
            (header::CONTENT_TYPE, "text/html; charset=utf-8"),
            (header::CACHE_CONTROL, "no-cache"),
            (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
            (header::REFERRER_POLICY, "same-origin"),
            (
                header::CONTENT_SECURITY_POLICY,
                "default-src 'self'; img-src 'self' data: blob:; style-src 'self' 'unsafe-inline'; \
                 connect-src 'self'; object-src 'none'; base-uri 'none'; frame-ancestors 'none'",
            ),
        ],
        index_html(),
    )
        .into_response()
}

#[derive(Deserialize)]
struct AssetQuery {
    v: Option<String>,
}

async fn asset(Path(file): Path<String>, Query(query): Query<AssetQuery>, headers: HeaderMap) -> Response {
    let Some((body, content_type, etag)) = lookup(&file) else {
        return (
            StatusCode::NOT_FOUND,
            [(header::CONTENT_TYPE, "application/problem+json")],
            serde_json::json!({
                "type": "about:blank",
                "title": "Not Found",
                "status": 404,
                "detail": format!("no asset named {file:?}"),
            })
            .to_string(),
        )
            .into_response();
    };
    let cache = if query.v.as_deref() == Some(version()) { "public, max-age=31536000, immutable" } else { "no-cache" };
    let etag_value = HeaderValue::from_static(etag);
    let matches = headers
        .get(header::IF_NONE_MATCH)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.split(',').any(|t| t.trim() == etag || t.trim() == "*"));
    let common = [
        (header::CACHE_CONTROL, HeaderValue::from_static(cache)),
        (header::ETAG, etag_value),
        (header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff")),
    ];
    if matches {
        return (StatusCode::NOT_MODIFIED, common).into_response();
    }
    (common, [(header::CONTENT_TYPE, HeaderValue::from_static(content_type))], body).into_response()
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::body::Body;
    use axum::http::Request;
    use tower::ServiceExt;

    async fn get(uri: &str, if_none_match: Option<&str>) -> Response {
        let mut req = Request::builder().uri(uri);
        if let Some(tag) = if_none_match {
            req = req.header(header::IF_NONE_MATCH, tag);
        }
        router::<()>().oneshot(req.body(Body::empty()).unwrap()).await.unwrap()
    }

    #[tokio::test]
    async fn page_names_versioned_assets() {
        let res = get("/", None).await;
        assert_eq!(res.status(), StatusCode::OK);
        assert!(res.headers()[header::CONTENT_TYPE].to_str().unwrap().starts_with("text/html"));
        assert_eq!(res.headers()[header::CACHE_CONTROL], "no-cache");
        let body = axum::body::to_bytes(res.into_body(), usize::MAX).await.unwrap();
        let html = std::str::from_utf8(&body).unwrap();
        assert!(html.contains(&format!("/assets/app.js?v={}", version())));
        assert!(!html.contains("{{v}}"));
    }

    #[tokio::test]
    async fn assets_have_types_and_cache_headers() {
        let v = version();
        for (file, ty) in [
            ("app.js", "text/javascript"),
            ("app.css", "text/css"),
            ("favicon.svg", "image/svg+xml"),
            ("examples.json", "application/json"),
        ] {
            let res = get(&format!("/assets/{file}?v={v}"), None).await;
            assert_eq!(res.status(), StatusCode::OK, "{file}");
            assert!(res.headers()[header::CONTENT_TYPE].to_str().unwrap().starts_with(ty));
            assert!(res.headers()[header::CACHE_CONTROL].to_str().unwrap().contains("immutable"));
            let etag = res.headers()[header::ETAG].to_str().unwrap().to_owned();
            let res = get(&format!("/assets/{file}"), Some(&etag)).await;
            assert_eq!(res.status(), StatusCode::NOT_MODIFIED, "{file}");
            assert_eq!(res.headers()[header::CACHE_CONTROL], "no-cache");
        }
        assert_eq!(get("/assets/nope.js", None).await.status(), StatusCode::NOT_FOUND);
    }

    #[test]
    fn every_example_is_embedded_and_parses() {
        let doc: serde_json::Value = serde_json::from_slice(examples_json()).unwrap();
        let list = doc["examples"].as_array().unwrap();
        assert_eq!(list.len(), EXAMPLES.len());
        for ex in list {
            let spec: serde_json::Value = serde_json::from_str(ex["text"].as_str().unwrap()).unwrap();
            assert!(spec["solvers"].is_array(), "{}", ex["name"]);
        }
    }
}
