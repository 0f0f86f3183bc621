//! Finds the parameter files' directory and reads every file in it; the model parses them.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use tuohy_model::Params;
use tuohy_model::params::{ASSET_FILES, Sources};

/// Where to look for `assets/` when no directory is given, in order.
fn candidates() -> Vec<PathBuf> {
    let mut dirs = Vec::new();
    if let Some(dir) = std::env::var_os("TUOHY_ASSETS") {
        dirs.push(PathBuf::from(dir));
        return dirs;
    }
    dirs.push(PathBuf::from("assets"));
    if let Ok(exe) = std::env::current_exe() {
        // gateway/target/<profile>/tuohy -> the repository's assets/
        if let Some(repo) = exe.ancestors().nth(4) {
            dirs.push(repo.join("assets"));
        }
    }
    dirs.push(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../assets"));
    dirs
}

/// Reads and validates every parameter file under `dir` (or the first directory found).
pub fn load(dir: Option<&Path>) -> anyhow::Result<Params> {
    let dir = match dir {
        Some(d) => d.to_path_buf(),
        None => {
            let tried = candidates();
            tried
                .iter()
                .find(|d| d.join(ASSET_FILES[0]).is_file())
                .cloned()
                .ok_or_else(|| {
                    let list: Vec<String> = tried.iter().map(|d| d.display().to_string()).collect();
                    anyhow::anyhow!(
                        "cannot find the parameter files (looked in {}); pass --assets DIR",
                        list.join(", ")
                    )
                })?
        }
    };
    let mut texts = Vec::with_capacity(ASSET_FILES.len());
    for file in ASSET_FILES {
        let path = dir.join(file);
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        texts.push((path.display().to_string(), text));
    }
    let t = |i: usize| (texts[i].0.as_str(), texts[i].1.as_str());
    let sources = Sources {
        holton: t(0),
        okamura: t(1),
        stack: t(2),
        pressures: t(3),
        properties: t(4),
        needles: t(5),
        training: t(6),
        spine: Some(t(7)),
    };
    Ok(Params::parse(&sources)?)
}
