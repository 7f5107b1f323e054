//! The layer rule the compiler keeps: the numerics crate depends on no service crate and does no I/O.
//! A dependency added to `crates/gearuq-numerics/Cargo.toml` that belongs to the service fails here, with the
//! name of the crate, before it can blur the layers.

use std::path::Path;

const NUMERICS: &str = "crates/gearuq-numerics";

/// Crates that belong to the service layers (runtime, HTTP, SQL, CLI, logging set-up, serialisation formats).
const SERVICE_CRATES: &[&str] = &[
    "tokio",
    "axum",
    "hyper",
    "tower",
    "tower-http",
    "sqlx",
    "clap",
    "tracing-subscriber",
    "reqwest",
    "utoipa",
    "serde_json",
    "gearuq",
];

/// Standard-library paths that do I/O, which no numerics source may name.
const IO_PATHS: &[&str] = &["std::fs", "std::net", "std::env", "std::process", "std::io::stdin", "std::io::stdout"];

fn read(relative: &str) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(relative);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()))
}

/// The crate names in the `[dependencies]`, `[dev-dependencies]` and `[build-dependencies]` tables.
fn dependency_names(manifest: &str) -> Vec<String> {
    let mut names = Vec::new();
    let mut in_dependencies = false;
    for line in manifest.lines().map(str::trim) {
        if line.starts_with('[') {
            in_dependencies = line.ends_with("dependencies]");
        } else if in_dependencies && !line.is_empty() && !line.starts_with('#') {
            if let Some((name, _)) = line.split_once('=') {
                names.push(name.trim().trim_matches('"').to_string());
            }
        }
    }
    names
}

fn rust_sources(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_sources(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

#[test]
fn the_numerics_crate_depends_on_no_service_crate() {
    let names = dependency_names(&read(&format!("{NUMERICS}/Cargo.toml")));
    assert!(names.iter().any(|n| n == "nalgebra"), "the manifest parser found no dependencies: {names:?}");
    for name in &names {
        assert!(
            !SERVICE_CRATES.contains(&name.as_str()),
            "{NUMERICS}/Cargo.toml depends on `{name}`, a service crate: the numerics must build without it"
        );
    }
}

#[test]
fn the_numerics_sources_do_no_io() {
    let mut sources = Vec::new();
    rust_sources(&Path::new(env!("CARGO_MANIFEST_DIR")).join(NUMERICS).join("src"), &mut sources);
    assert!(sources.len() > 10, "found only {} sources", sources.len());
    for path in sources {
        let text = std::fs::read_to_string(&path).unwrap();
        for io in IO_PATHS {
            assert!(!text.contains(io), "{} names `{io}`: the numerics do no I/O", path.display());
        }
    }
}

#[test]
fn the_manifest_parser_reads_each_table() {
    let manifest = "[package]\nname = \"x\"\n[dependencies]\na = \"1\"\nb = { version = \"2\" }\n[dev-dependencies]\n\
                    c = \"3\"\n[lints.rust]\nd = \"deny\"\n";
    assert_eq!(dependency_names(manifest), ["a", "b", "c"]);
}
