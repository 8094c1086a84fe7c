//! The shell blocks of `README.md` and `docs/api.md`, run with bash against the real app so that
//! they cannot rot (docs/testing.md, "The docs snippets").
//!
//! Each file's ` ```sh ` / ` ```bash ` blocks run in order in one bash session (`set -Eeuo
//! pipefail`), as a user pasting them one after another would, in a temporary folder with the
//! repository's `examples/` linked into it, with `AVRECON_URL` set to the test app's address and
//! the built `avrecon` binary first on `PATH`. A block preceded by the line `<!-- not-run -->` is
//! skipped (set-up commands, `cargo run`). A failing command fails the test, named by its file
//! and Markdown line.

use std::path::Path;
use std::time::Duration;

use super::support::TestApp;

/// The line that, right before a fence, keeps a block from being run.
const NOT_RUN: &str = "<!-- not-run -->";

/// A runnable shell block: the Markdown line of its first command (1-based) and its text.
#[derive(Debug, PartialEq, Eq)]
struct Block {
    line: usize,
    text: String,
}

/// The runnable shell blocks of a Markdown text, in order: fences opened with ```` ```sh ```` or
/// ```` ```bash ````, unless the last non-blank line before the fence is [`NOT_RUN`]. Other
/// fences (json, plain text) are passed over, their contents never taken for fences.
fn shell_blocks(markdown: &str) -> Vec<Block> {
    let mut blocks = Vec::new();
    let mut open: Option<(bool, usize, Vec<&str>)> = None;
    let mut previous = "";
    for (i, line) in markdown.lines().enumerate() {
        let trimmed = line.trim();
        match open.take() {
            Some((run, first, lines)) if trimmed == "```" => {
                if run {
                    blocks.push(Block { line: first, text: lines.join("\n") + "\n" });
                }
            }
            Some((run, first, mut lines)) => {
                lines.push(line);
                open = Some((run, first, lines));
            }
            None => {
                if let Some(info) = trimmed.strip_prefix("```") {
                    let shell = matches!(info.trim(), "sh" | "bash");
                    open = Some((shell && previous != NOT_RUN, i + 2, Vec::new()));
                }
            }
        }
        if !trimmed.is_empty() {
            previous = trimmed;
        }
    }
    assert!(open.is_none(), "a code fence is never closed");
    blocks
}

/// The `./block-K.sh:LINE` frames of the failure marker (innermost first), as `doc:line` of the
/// Markdown file.
fn failing_lines(doc: &str, blocks: &[Block], stderr: &str) -> Vec<String> {
    let Some(marker) = stderr.lines().rev().find_map(|l| l.strip_prefix("docs-snippet-failed"))
    else {
        return Vec::new();
    };
    marker
        .split_whitespace()
        .filter_map(|frame| {
            let (file, line) = frame.rsplit_once(':')?;
            let file = file.trim_start_matches("./");
            let k: usize = file.strip_prefix("block-")?.strip_suffix(".sh")?.parse().ok()?;
            let line: usize = line.parse().ok()?;
            Some(format!("{doc}:{}", blocks.get(k)?.line + line.max(1) - 1))
        })
        .collect()
}

/// Run the blocks of `doc` (a path from the repository root) against a fresh app; at least
/// `min_blocks` must be found.
async fn run_doc(doc: &str, min_blocks: usize) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let markdown = std::fs::read_to_string(root.join(doc)).expect("read the doc");
    let blocks = shell_blocks(&markdown);
    assert!(
        blocks.len() >= min_blocks,
        "{doc}: {} runnable shell blocks found, expected at least {min_blocks}",
        blocks.len()
    );

    let app = TestApp::spawn(2).await;
    let dir = tempfile::tempdir().expect("temp dir");
    std::os::unix::fs::symlink(root.join("examples"), dir.path().join("examples"))
        .expect("link examples");
    // On an error, print each frame of the call stack as file:line (the block being run, and the
    // block that defined a function it called), then exit (set -e).
    let mut driver = String::from(
        "set -Eeuo pipefail\n\
         trap '{ printf docs-snippet-failed; printf \" %s:%s\" \"${BASH_SOURCE[0]}\" \"$LINENO\"; \
         for ((i = 1; i < ${#BASH_SOURCE[@]}; i++)); do \
         printf \" %s:%s\" \"${BASH_SOURCE[$i]}\" \"${BASH_LINENO[$((i - 1))]}\"; done; echo; } >&2' ERR\n",
    );
    for (k, block) in blocks.iter().enumerate() {
        let name = format!("block-{k}.sh");
        std::fs::write(dir.path().join(&name), &block.text).expect("write block");
        driver.push_str(&format!("echo '### {doc}:{}' >&2\nsource ./{name}\n", block.line));
    }
    driver.push_str("echo docs-snippets-done\n");
    std::fs::write(dir.path().join("driver.sh"), driver).expect("write driver");

    let bin = Path::new(env!("CARGO_BIN_EXE_avrecon")).parent().expect("bin dir");
    let path = std::env::var_os("PATH").unwrap_or_default();
    let path = std::env::join_paths(
        std::iter::once(bin.to_path_buf()).chain(std::env::split_paths(&path)),
    )
    .expect("PATH");
    let run = tokio::process::Command::new("bash")
        .arg("driver.sh")
        .current_dir(dir.path())
        .env("AVRECON_URL", &app.base)
        .env("PATH", path)
        .env("NO_COLOR", "1")
        .stdin(std::process::Stdio::null())
        .kill_on_drop(true)
        .output();
    // Not a timing assertion: a guard so that a block polling a job that never ends cannot hang
    // the test run.
    let out = tokio::time::timeout(Duration::from_secs(1800), run)
        .await
        .unwrap_or_else(|_| panic!("{doc}: the shell blocks still run after 30 minutes"))
        .expect("bash runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let lines = failing_lines(doc, &blocks, &stderr);
    assert!(
        out.status.success() && stdout.trim_end().ends_with("docs-snippets-done"),
        "{doc}: a shell block failed ({}) at {}\n--- stdout\n{stdout}\n--- stderr\n{stderr}",
        out.status,
        if lines.is_empty() { "an unknown line".to_owned() } else { lines.join(", called from ") },
    );
    app.stop().await;
}

#[tokio::test]
async fn the_readme_shell_blocks_run_as_written() {
    // The helpers, and one job of each kind: sonar, room audio, vision, audio + vision.
    run_doc("README.md", 5).await;
}

#[tokio::test]
async fn the_api_doc_shell_blocks_run_as_written() {
    run_doc("docs/api.md", 12).await;
}

#[test]
fn shell_blocks_are_taken_with_their_lines_and_marked_ones_skipped() {
    let markdown = "# t\n\
                    \n\
                    ```sh\n\
                    echo one\n\
                    echo two\n\
                    ```\n\
                    <!-- not-run -->\n\
                    \n\
                    ```sh\n\
                    cargo run\n\
                    ```\n\
                    ```json\n\
                    {\"a\": \"```sh\"}\n\
                    ```\n\
                    text\n\
                    ```bash\n\
                    echo three\n\
                    ```\n";
    assert_eq!(
        shell_blocks(markdown),
        [
            Block { line: 4, text: "echo one\necho two\n".into() },
            Block { line: 17, text: "echo three\n".into() },
        ]
    );
    let blocks = shell_blocks(markdown);
    let stderr = "### x\ndocs-snippet-failed ./block-0.sh:3 ./block-1.sh:1 driver.sh:9\n";
    assert_eq!(failing_lines("t.md", &blocks, stderr), ["t.md:6", "t.md:17"]);
}
