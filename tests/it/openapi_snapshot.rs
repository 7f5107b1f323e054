//! `openapi/openapi.json` is the generated document, checked in so reviewers see API changes in diffs.
//! Regenerate with `UPDATE_OPENAPI=1 cargo test --test it openapi_snapshot`.

#[test]
fn checked_in_openapi_document_matches_the_router() {
    let doc = gearuq::api::openapi();
    let json = serde_json::to_string_pretty(&doc).unwrap() + "\n";
    let value: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(value["openapi"], "3.1.0");
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("openapi/openapi.json");
    if std::env::var_os("UPDATE_OPENAPI").is_some() {
        std::fs::write(&path, &json).unwrap();
    }
    let stored = std::fs::read_to_string(&path).expect("openapi/openapi.json exists (UPDATE_OPENAPI=1 to write it)");
    assert!(
        stored == json,
        "openapi/openapi.json is stale: run UPDATE_OPENAPI=1 cargo test --test it openapi_snapshot"
    );
}
