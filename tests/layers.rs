//! The workspace's dependency graph keeps its layers: the controller links no emulator, the
//! emulators do not link each other, and the pure libraries link neither tokio nor the bus.
//!
//! Read from `cargo metadata`: normal and build dependencies, transitively.

use std::collections::{BTreeMap, BTreeSet};
use std::process::Command;

use serde_json::Value;

/// Workspace package name → every package it links, transitively through the workspace's own
/// packages (normal and build dependencies; the external ones by name).
fn closures() -> BTreeMap<String, BTreeSet<String>> {
    // `--no-deps`: the declared dependencies of the workspace's packages, without resolving the
    // registry (nothing to download, whatever the platform).
    let out = Command::new(env!("CARGO"))
        .args(["metadata", "--format-version", "1", "--no-deps"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("cargo metadata runs");
    assert!(
        out.status.success(),
        "cargo metadata: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let meta: Value = serde_json::from_slice(&out.stdout).expect("cargo metadata prints JSON");
    let direct: BTreeMap<String, Vec<String>> = meta["packages"]
        .as_array()
        .expect("a package list")
        .iter()
        .map(|p| {
            let deps = p["dependencies"]
                .as_array()
                .expect("a dependency list")
                .iter()
                .filter(|d| d["kind"].is_null() || d["kind"] == "build")
                .map(|d| d["name"].as_str().expect("a name").to_owned())
                .collect();
            (p["name"].as_str().expect("a name").to_owned(), deps)
        })
        .collect();
    direct
        .keys()
        .map(|name| {
            let mut seen = BTreeSet::new();
            let mut stack = direct[name].clone();
            while let Some(dep) = stack.pop() {
                if seen.insert(dep.clone()) {
                    stack.extend(direct.get(&dep).cloned().unwrap_or_default());
                }
            }
            (name.clone(), seen)
        })
        .collect()
}

fn assert_links_none(graph: &BTreeMap<String, BTreeSet<String>>, package: &str, banned: &[&str]) {
    let links = graph
        .get(package)
        .unwrap_or_else(|| panic!("no package {package} in the workspace"));
    let found: Vec<&&str> = banned.iter().filter(|b| links.contains(**b)).collect();
    assert!(found.is_empty(), "{package} links {found:?}");
}

#[test]
fn the_controller_links_no_emulator() {
    let graph = closures();
    assert_links_none(
        &graph,
        "controller",
        &[
            "drive-emulator",
            "encoder-emulator",
            "emulator-program",
            "slave",
            "sim",
        ],
    );
}

#[test]
fn the_emulators_do_not_link_each_other_or_the_controller() {
    let graph = closures();
    assert_links_none(
        &graph,
        "drive-emulator",
        &["encoder-emulator", "controller", "sim"],
    );
    assert_links_none(
        &graph,
        "encoder-emulator",
        &["drive-emulator", "controller", "sim"],
    );
}

#[test]
fn pure_libraries_link_neither_tokio_nor_the_bus() {
    let graph = closures();
    for package in [
        "protocol", "design", "plant", "slave", "eds", "timing", "rig",
    ] {
        assert_links_none(&graph, package, &["tokio", "bus", "socketcan"]);
    }
}

#[test]
fn the_check_sees_a_dependency_that_is_there() {
    let graph = closures();
    // The simulated rig links both emulators and the controller: the closure finds them.
    for dep in ["controller", "drive-emulator", "encoder-emulator", "tokio"] {
        assert!(graph["sim"].contains(dep), "sim should link {dep}");
    }
}
