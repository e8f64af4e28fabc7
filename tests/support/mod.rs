//! What several test files share: fresh scratch folders.

use std::path::PathBuf;

/// `<temp>/grove-<group>-<name>-<pid>`, removed if an earlier run left it (not created).
pub fn tmp(group: &str, name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("grove-{group}-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}
