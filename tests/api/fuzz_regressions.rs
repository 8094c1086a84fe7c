//! Replays every input saved under `tests/fuzz/regressions/<target>/` (crashes the fuzzers found,
//! kept once fixed, plus hand-made hostile seeds) through the same checks as the fuzz targets.

#[path = "../fuzz/checks.rs"]
mod checks;

fn replay(target: &str, check: fn(&[u8])) -> usize {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fuzz/regressions")
        .join(target);
    let mut count = 0;
    for entry in std::fs::read_dir(&dir).expect("regressions folder").flatten() {
        let bytes = std::fs::read(entry.path()).expect("read input");
        check(&bytes);
        count += 1;
    }
    count
}

#[test]
fn saved_fuzz_inputs_still_pass() {
    let counts = [
        ("manifest", replay("manifest", checks::manifest)),
        ("wav", replay("wav", checks::wav)),
        ("aris", replay("aris", checks::aris)),
        ("image_header", replay("image_header", checks::image_header)),
    ];
    for (target, count) in counts {
        assert!(count > 0, "tests/fuzz/regressions/{target} holds no input");
    }
}
