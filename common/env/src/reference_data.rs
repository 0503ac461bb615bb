//! Where the project finds the shared reference material (`../shared` next to the checkout).

use std::path::PathBuf;

/// The shared folder: `$IMAGINE_SHARED` if set, else `shared/` beside the repository root.
pub fn shared_dir() -> PathBuf {
    if let Some(p) = std::env::var_os("IMAGINE_SHARED") {
        return PathBuf::from(p);
    }
    // This crate is common/env, two levels below the repository root; shared/ sits beside the root.
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../..")
        .join("shared")
}

/// A file under the shared folder, with an error that says where it was looked for.
pub fn shared_file(rel: &str) -> Result<PathBuf, String> {
    let p = shared_dir().join(rel);
    if p.exists() {
        Ok(p)
    } else {
        Err(format!(
            "{} not found (set IMAGINE_SHARED to the folder holding the shared data)",
            p.display()
        ))
    }
}
