//! The layer order of docs/design.md ("## Layers") as a test: every `crate::` path in `src/`
//! names a module at the importer's layer or below it. The order is read from the document
//! itself, so the map and the code cannot drift apart.

use std::collections::BTreeMap;
use std::path::Path;

/// The crate's root re-exports (`lib.rs`'s `pub use`), by the module that defines them.
const REEXPORTS: &[(&str, &str)] = &[
    ("Transition", "backend"),
    ("BatchEnv", "env"),
    ("EnvOptions", "env"),
    ("RewardVariant", "env"),
    ("Error", "error"),
    ("Result", "error"),
    ("Evaluator", "eval"),
    ("Backend", "planner"),
    ("Planner", "planner"),
    ("SearchConfig", "search"),
];

/// Module -> layer (0 = the top) from the document's layer list: one entry per line that starts
/// in the first column, names before the first two spaces, several names split by commas.
fn layers(design: &str) -> BTreeMap<String, usize> {
    let block = design
        .split("## Layers")
        .nth(1)
        .and_then(|s| s.split("```text").nth(1))
        .and_then(|s| s.split("```").next())
        .expect("docs/design.md has a `## Layers` section with a text block");
    let mut out = BTreeMap::new();
    let mut layer = 0;
    for line in block.lines() {
        if line.is_empty() || line.starts_with(' ') {
            continue;
        }
        let head = line.split("  ").next().unwrap_or("");
        for name in head.split(',') {
            let name = name.trim().trim_end_matches('/').trim_end_matches(".rs");
            out.insert(name.to_string(), layer);
        }
        layer += 1;
    }
    // The last line lists rng, error and, in its text, interrupt.rs.
    if let Some(&l) = out.get("rng") {
        out.entry("interrupt".into()).or_insert(l);
    }
    out
}

/// The modules a source text names through `crate::` (grouped `crate::{a, b::c}` included;
/// comment lines skipped; root re-exports mapped to their modules).
fn imports(source: &str) -> Vec<String> {
    let code: String = source
        .lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n");
    let ident = |s: &str| -> String {
        s.chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect()
    };
    let mut out = vec![];
    let mut rest = code.as_str();
    while let Some(i) = rest.find("crate::") {
        // `$crate::` (a macro) and `grove_crate::` are not this crate's paths here.
        let before = rest[..i].chars().last();
        rest = &rest[i + "crate::".len()..];
        if matches!(before, Some(c) if c.is_ascii_alphanumeric() || c == '_' || c == '$') {
            continue;
        }
        if let Some(group) = rest.strip_prefix('{') {
            let end = group.find('}').unwrap_or(group.len());
            // Nested groups are rare; the first segment of each top-level item is the module.
            for item in group[..end].split(',') {
                let m = ident(item.trim());
                if !m.is_empty() {
                    out.push(m);
                }
            }
        } else {
            out.push(ident(rest));
        }
    }
    out.into_iter()
        .map(|m| {
            REEXPORTS
                .iter()
                .find(|(name, _)| *name == m)
                .map_or(m.clone(), |(_, module)| module.to_string())
        })
        .collect()
}

/// The upward imports of module `module`'s source text under `order`: (imported module).
fn upward(order: &BTreeMap<String, usize>, module: &str, source: &str) -> Vec<String> {
    let Some(&own) = order.get(module) else {
        return vec![];
    };
    imports(source)
        .into_iter()
        .filter(|m| m != module && order.get(m).is_some_and(|&l| l < own))
        .collect()
}

/// Every `.rs` file under `dir`, recursively.
fn sources(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            sources(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

#[test]
fn nothing_in_src_imports_a_layer_above_its_own() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let order = layers(&std::fs::read_to_string(root.join("docs/design.md")).unwrap());
    // Every top-level module of src/ is on the map.
    let src = root.join("src");
    let mut files = vec![];
    sources(&src, &mut files);
    files.sort();
    let mut wrong = vec![];
    for f in &files {
        let rel = f
            .strip_prefix(&src)
            .unwrap()
            .to_string_lossy()
            .replace('\\', "/");
        let module = rel.split('/').next().unwrap().trim_end_matches(".rs");
        if module == "lib" || module == "bin" {
            continue;
        }
        assert!(
            order.contains_key(module),
            "src/{rel}: module `{module}` is not in docs/design.md's layer list"
        );
        for m in upward(&order, module, &std::fs::read_to_string(f).unwrap()) {
            wrong.push(format!("src/{rel} ({module}) imports {m}"));
        }
    }
    wrong.sort();
    wrong.dedup();
    assert!(
        wrong.is_empty(),
        "upward imports against docs/design.md's layers:\n{}",
        wrong.join("\n")
    );
}

/// The check sees what it must: an upward import, plain or grouped or through a re-export,
/// fails; a downward one, a comment and a macro's `$crate::` do not.
#[test]
fn an_upward_import_is_caught() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let order = layers(&std::fs::read_to_string(root.join("docs/design.md")).unwrap());
    assert!(order["train"] < order["env"] && order["planner"] < order["env"]);
    assert_eq!(
        upward(&order, "env", "use crate::train::TrainConfig;"),
        ["train"]
    );
    assert_eq!(
        upward(&order, "env", "use crate::{error::Result, sweep::load};"),
        ["sweep"]
    );
    assert_eq!(
        upward(&order, "env", "fn f(p: &mut crate::Planner) {}"),
        ["planner"]
    );
    assert!(upward(&order, "env", "use crate::error::Result;\nuse crate::rng;").is_empty());
    assert!(upward(&order, "env", "// crate::train::TrainConfig in a comment").is_empty());
    assert!(upward(&order, "forest", "$crate::forest::NONE; $crate::planner::X").is_empty());
    assert!(upward(&order, "train", "use crate::env::make;").is_empty());
}
