//! The layering rules of the crate (the Layout in the crate docs), checked on the source text:
//! `core/` imports none of the HTTP, job, storage, kind, synthesis or command-line layers, nor
//! axum, sqlx or tokio, outside its tests; `jobs/` names no kind; `storage/` uses the leaf
//! [`crate::domain`], not `jobs/`. A rule broken here fails `cargo test`, naming the file and
//! the line.

use std::path::{Path, PathBuf};

/// Every `.rs` file below `dir`.
fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut files = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let entries = std::fs::read_dir(&d).unwrap_or_else(|e| panic!("{}: {e}", d.display()));
        for entry in entries.flatten() {
            let path = entry.path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|x| x == "rs") {
                files.push(path);
            }
        }
    }
    files.sort();
    files
}

/// The lines of `text` that are not comments and not inside a `#[cfg(test)]` item, with their
/// line numbers (1-based).
fn code_lines(text: &str) -> Vec<(usize, &str)> {
    let mut out = Vec::new();
    let mut skip_depth: Option<i64> = None;
    let mut pending_test_attr = false;
    let mut depth: i64 = 0;
    for (i, line) in text.lines().enumerate() {
        let code = line.split("//").next().unwrap_or("");
        let trimmed = code.trim();
        let opens = code.matches('{').count() as i64;
        let closes = code.matches('}').count() as i64;
        if skip_depth.is_none() && trimmed.starts_with("#[cfg(test)]") {
            pending_test_attr = true;
            continue;
        }
        if pending_test_attr && skip_depth.is_none() && !trimmed.starts_with("#[") {
            pending_test_attr = false;
            if opens > closes {
                skip_depth = Some(depth);
            } else {
                // A one-line item (`mod tests;`, a `use`): skipped alone.
                depth += opens - closes;
                continue;
            }
        }
        depth += opens - closes;
        match skip_depth {
            Some(d) if depth <= d => skip_depth = None,
            Some(_) => {}
            None => out.push((i + 1, code)),
        }
    }
    out
}

/// `file:line: text` for every code line under `dir` (test files and test items left out)
/// that contains one of `forbidden`.
fn violations(dir: &str, forbidden: &[&str]) -> Vec<String> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut found = Vec::new();
    for path in rust_files(&root.join(dir)) {
        if path.file_name().is_some_and(|n| n == "tests.rs") {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{e}"));
        for (n, line) in code_lines(&text) {
            if let Some(word) = forbidden.iter().find(|w| line.contains(*w)) {
                let shown = path.strip_prefix(&root).unwrap_or(&path).display();
                found.push(format!("src/{shown}:{n}: `{word}` in `{}`", line.trim()));
            }
        }
    }
    found
}

#[test]
fn core_imports_no_outer_layer_outside_its_tests() {
    let outer = [
        "crate::http",
        "crate::jobs",
        "crate::storage",
        "crate::kinds",
        "crate::synth",
        "crate::cli",
        "crate::app",
        "crate::config",
        "crate::metrics",
        "axum::",
        "sqlx::",
        "tokio::",
    ];
    let found = violations("core", &outer);
    assert!(found.is_empty(), "core/ must stay pure:\n{}", found.join("\n"));
}

#[test]
fn the_job_machinery_names_no_kind() {
    let kinds = ["crate::kinds", "\"room\"", "\"sonar\"", "Room", "Sonar"];
    let found = violations("jobs", &kinds);
    assert!(found.is_empty(), "jobs/ is generic:\n{}", found.join("\n"));
}

#[test]
fn storage_uses_the_domain_leaf_not_the_jobs_layer() {
    let found = violations("storage", &["crate::jobs", "crate::kinds", "crate::http"]);
    assert!(found.is_empty(), "storage/ depends on domain only:\n{}", found.join("\n"));
}

#[test]
fn the_checker_sees_a_forbidden_import_and_skips_test_items() {
    let text = "use crate::core::geometry;\nuse crate::jobs::Registry;\n\n#[cfg(test)]\nmod tests {\n    use crate::synth::rng::Rng;\n    fn f() {\n        let _ = 1;\n    }\n}\nfn after() {}\n";
    let lines: Vec<&str> = code_lines(text).into_iter().map(|(_, l)| l).collect();
    assert!(lines.contains(&"use crate::jobs::Registry;"));
    assert!(lines.contains(&"fn after() {}"));
    assert!(!lines.iter().any(|l| l.contains("crate::synth")), "{lines:?}");
}
