//! The crate's layers point one way (README, `docs/architecture.md`): every `crate::`
//! path in `src/<layer>/` names the layer itself or a layer below it. A lower layer that
//! imports a higher one, or two that import each other, fail this test with the file and
//! the line.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Top-level modules of `src/`, lowest first, with the layers each may import.
const LAYERS: &[(&str, &[&str])] = &[
    ("model", &[]),
    ("kernels", &["model"]),
    ("backend", &["kernels", "model"]),
    ("run", &["backend", "kernels", "model"]),
    ("paper", &["backend", "kernels", "model"]),
];

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("read src/") {
        let path = entry.expect("dir entry").path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// Every `crate::<module>` reference in `text` with its line number (comments included:
/// a doc link to a higher layer is a dependency of the reader too).
fn crate_refs(text: &str) -> Vec<(usize, String)> {
    let mut refs = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let mut rest = line;
        while let Some(i) = rest.find("crate::") {
            let tail = &rest[i + "crate::".len()..];
            let name: String = tail
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            // `bgn_ensemble::` is not `crate::`, and `$crate::` does not occur here.
            let before = &rest[..i];
            if !before.ends_with("bgn_ensemble::") && !name.is_empty() {
                refs.push((n + 1, name));
            }
            rest = tail;
        }
    }
    refs
}

#[test]
fn layers_import_only_layers_below_them() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let allowed: BTreeMap<&str, &[&str]> = LAYERS.iter().copied().collect();
    let mut violations = Vec::new();
    let mut seen = 0;
    for (layer, may) in &allowed {
        let mut files = Vec::new();
        rust_files(&src.join(layer), &mut files);
        assert!(!files.is_empty(), "src/{layer}/ has no Rust files");
        for file in files {
            let text = std::fs::read_to_string(&file).expect("read source");
            for (line, name) in crate_refs(&text) {
                seen += 1;
                if name != *layer && !may.contains(&name.as_str()) {
                    violations.push(format!(
                        "{}:{line}: layer `{layer}` uses `crate::{name}` (it may use {:?})",
                        file.strip_prefix(&src).unwrap_or(&file).display(),
                        may
                    ));
                }
            }
        }
    }
    assert!(
        seen > 50,
        "found only {seen} crate:: paths: is the scan broken?"
    );
    assert!(violations.is_empty(), "{}", violations.join("\n"));
}

#[test]
fn every_top_level_module_is_a_known_layer() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let lib = std::fs::read_to_string(src.join("lib.rs")).expect("read lib.rs");
    for line in lib.lines() {
        if let Some(m) = line.strip_prefix("pub mod ") {
            let m = m.trim_end_matches(';');
            assert!(
                LAYERS.iter().any(|(l, _)| *l == m),
                "lib.rs declares `{m}`, which tests/layers.rs does not place in a layer"
            );
        }
    }
}
