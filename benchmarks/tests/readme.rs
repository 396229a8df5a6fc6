//! The README's Rust example is `examples/readme.rs` (which the build compiles): keep them equal.

#[test]
fn readme_example_matches_the_compiled_example() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let readme = std::fs::read_to_string(root.join("../README.md")).unwrap_or_default();
    let example = std::fs::read_to_string(root.join("examples/readme.rs")).unwrap_or_default();
    let start = readme.find("```rust\n").map(|i| i + "```rust\n".len());
    let snippet = start.and_then(|s| readme[s..].find("```").map(|e| &readme[s..s + e]));
    let Some(snippet) = snippet else {
        panic!("README.md has no ```rust block");
    };
    let body: String = example.lines().skip(1).map(|l| format!("{l}\n")).collect();
    assert_eq!(
        snippet, body,
        "README.md's example and examples/readme.rs differ"
    );
}
