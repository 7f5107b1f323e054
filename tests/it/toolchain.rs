//! The toolchains the repository names agree: the Docker image builds with a Rust at least as new as the crates'
//! `rust-version`, and every crate of the workspace declares the same `rust-version`.

use std::path::Path;

/// A Rust version as `(major, minor, patch)`; a missing patch is 0 (`rust:1.89` is the newest 1.89.x).
type Version = (u32, u32, u32);

fn read(relative: &str) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(relative);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()))
}

/// Parses `1.89` or `1.89.0`; None for anything else.
fn parse_version(text: &str) -> Option<Version> {
    let mut parts = text.split('.').map(|p| p.parse::<u32>().ok());
    let major = parts.next()??;
    let minor = parts.next()??;
    let patch = match parts.next() {
        Some(p) => p?,
        None => 0,
    };
    parts.next().is_none().then_some((major, minor, patch))
}

/// The `rust-version` of a manifest's `[package]` section.
fn rust_version(manifest: &str) -> Version {
    let text = read(manifest);
    let mut in_package = false;
    for line in text.lines().map(str::trim) {
        if line.starts_with('[') {
            in_package = line == "[package]";
        } else if in_package {
            if let Some(value) = line.strip_prefix("rust-version").map(str::trim).and_then(|r| r.strip_prefix('=')) {
                let value = value.trim().trim_matches('"');
                return parse_version(value)
                    .unwrap_or_else(|| panic!("{manifest}: rust-version {value:?} is not a version like \"1.89\""));
            }
        }
    }
    panic!("{manifest} has no rust-version in its [package] section");
}

/// The versions of every `FROM rust:X.Y[-variant]` line of the Dockerfile.
fn dockerfile_rust_versions() -> Vec<Version> {
    read("docker/Dockerfile")
        .lines()
        .filter_map(|line| line.trim().strip_prefix("FROM rust:"))
        .map(|image| {
            let tag = image.split_whitespace().next().unwrap_or("");
            let version = tag.split('-').next().unwrap_or("");
            parse_version(version)
                .unwrap_or_else(|| panic!("docker/Dockerfile: `FROM rust:{tag}` does not name a version like 1.89"))
        })
        .collect()
}

/// The workspace's member paths (`members = ["crates/..."]` under `[workspace]`).
fn workspace_members() -> Vec<String> {
    let text = read("Cargo.toml");
    let start = text.find("members").expect("Cargo.toml has a [workspace] members list");
    let list = &text[start..];
    let list = &list[list.find('[').expect("members = [...]") + 1..list.find(']').expect("members = [...]")];
    list.split(',').map(|m| m.trim().trim_matches('"').to_string()).filter(|m| !m.is_empty()).collect()
}

fn show((major, minor, patch): Version) -> String {
    format!("{major}.{minor}.{patch}")
}

#[test]
fn dockerfile_rust_is_at_least_the_crates_rust_version() {
    let required = rust_version("Cargo.toml");
    let images = dockerfile_rust_versions();
    assert!(!images.is_empty(), "docker/Dockerfile has no `FROM rust:X.Y` build stage");
    for image in images {
        assert!(
            image >= required,
            "docker/Dockerfile builds with rust:{} but Cargo.toml's rust-version is {}: \
             fix the `FROM rust:` line of docker/Dockerfile (or the rust-version in Cargo.toml)",
            show(image),
            show(required)
        );
    }
}

#[test]
fn every_workspace_crate_declares_the_same_rust_version() {
    let root = rust_version("Cargo.toml");
    for member in workspace_members() {
        let manifest = format!("{member}/Cargo.toml");
        let version = rust_version(&manifest);
        assert_eq!(
            version,
            root,
            "{manifest} has rust-version {} but Cargo.toml has {}: make {manifest}'s rust-version match Cargo.toml's",
            show(version),
            show(root)
        );
    }
}

#[test]
fn dockerfile_copies_every_workspace_crate() {
    let dockerfile = read("docker/Dockerfile");
    let sources: Vec<&str> = dockerfile
        .lines()
        .filter_map(|line| line.trim().strip_prefix("COPY "))
        .filter(|args| !args.starts_with("--from"))
        .flat_map(|args| {
            let words: Vec<&str> = args.split_whitespace().collect();
            words[..words.len().saturating_sub(1)].to_vec()
        })
        .collect();
    for member in workspace_members() {
        let copied = sources.iter().any(|s| {
            let s = s.trim_end_matches('/');
            member == s || member.starts_with(&format!("{s}/"))
        });
        assert!(copied, "docker/Dockerfile does not COPY the workspace member {member}: add `COPY {member} {member}`");
    }
}

#[test]
fn versions_parse_and_order() {
    assert_eq!(parse_version("1.89"), Some((1, 89, 0)));
    assert_eq!(parse_version("1.89.1"), Some((1, 89, 1)));
    assert_eq!(parse_version("1.x"), None);
    assert_eq!(parse_version("1.89.0.1"), None);
    assert!(parse_version("1.85").unwrap() < parse_version("1.89").unwrap());
    assert!(parse_version("1.100").unwrap() > parse_version("1.89").unwrap());
}
