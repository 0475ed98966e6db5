//! The 3DMatch / 3DLoMatch benchmark layout.
//!
//! A root is a folder of scene folders. A scene folder holds the fragments
//! `cloud_bin_<i>.ply` or `cloud_bin_<i>.npy`; its `gt.log` (required),
//! `gt.info` and `gt_overlap.log` (both optional) lie either beside the
//! fragments or in a sibling `<scene>-evaluation/` folder (the official
//! layout). A root may hold both `<scene>/` and `<scene>-evaluation/`. A root
//! that itself holds `gt.log` is read as a single scene; gt files kept under
//! a root of their own are read by [`ThreeDMatchBenchmark::open_split`].
//!
//! Opening reads the gt files only; fragments are looked up on demand by
//! [`Scene::fragment_path`] (or all at once by
//! [`ThreeDMatchBenchmark::check_fragments`]).

use super::error::{Result, ScanError};
use super::gt_files::{read_gt_info, read_gt_log, read_gt_overlap, GtPair};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One scene: its fragments and its ground-truth pairs.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// The scene folder's name (e.g. `7-scenes-redkitchen`).
    pub name: String,
    /// Folder of the `cloud_bin_<i>` fragments.
    pub fragment_dir: PathBuf,
    /// Folder holding `gt.log` (the fragment folder or `<scene>-evaluation`).
    pub gt_dir: PathBuf,
    /// The pairs of `gt.log`, in file order, with `gt.info` / `gt_overlap.log`
    /// entries attached where those files have them.
    pub pairs: Vec<GtPair>,
}

/// The entries of the optional gt file `path` (read by `read`) keyed by `(target, source)`,
/// with `entry` giving each one's key and value; empty when the file is absent.
fn by_pair<T, V>(
    path: &Path,
    read: impl FnOnce(&Path) -> Result<Vec<T>>,
    entry: impl FnMut(T) -> ((usize, usize), V),
) -> Result<BTreeMap<(usize, usize), V>> {
    if !path.is_file() {
        return Ok(BTreeMap::new());
    }
    Ok(read(path)?.into_iter().map(entry).collect())
}

impl Scene {
    /// Reads the gt files of one scene.
    pub fn open(name: &str, fragment_dir: &Path, gt_dir: &Path) -> Result<Scene> {
        let mut pairs = read_gt_log(gt_dir.join("gt.log"))?;
        let info = by_pair(
            &gt_dir.join("gt.info"),
            |p| read_gt_info(p),
            |g| ((g.target, g.source), g.info),
        )?;
        let overlap = by_pair(
            &gt_dir.join("gt_overlap.log"),
            |p| read_gt_overlap(p),
            |g| ((g.target, g.source), g.overlap),
        )?;
        // gt.log pairs start without either; a pair the other files lack stays so.
        for p in &mut pairs {
            let key = (p.target, p.source);
            p.info = info.get(&key).copied();
            p.overlap = overlap.get(&key).copied();
        }
        Ok(Scene {
            name: name.to_string(),
            fragment_dir: fragment_dir.to_path_buf(),
            gt_dir: gt_dir.to_path_buf(),
            pairs,
        })
    }

    /// `cloud_bin_<idx>.ply` if it exists, else `cloud_bin_<idx>.npy`.
    pub fn fragment_path(&self, idx: usize) -> Result<PathBuf> {
        let stem = format!("cloud_bin_{idx}");
        for ext in ["ply", "npy"] {
            let p = self.fragment_dir.join(format!("{stem}.{ext}"));
            if p.is_file() {
                return Ok(p);
            }
        }
        Err(ScanError::BadLayout {
            path: self.fragment_dir.join(format!("{stem}.ply")),
            msg: format!("scene {}: no {stem}.ply or {stem}.npy", self.name),
        })
    }
}

/// A 3DMatch-layout benchmark root.
#[derive(Clone, Debug, PartialEq)]
pub struct ThreeDMatchBenchmark {
    pub root: PathBuf,
    /// Scenes sorted by name.
    pub scenes: Vec<Scene>,
}

impl ThreeDMatchBenchmark {
    /// Finds the scenes under `root` and reads their gt files.
    pub fn open(root: impl AsRef<Path>) -> Result<Self> {
        let root = root.as_ref();
        let layout = |msg: String| ScanError::BadLayout {
            path: root.to_path_buf(),
            msg,
        };
        if root.join("gt.log").is_file() {
            let name = root
                .file_name()
                .map_or("scene".into(), |n| n.to_string_lossy().into_owned());
            let scenes = vec![Scene::open(&name, root, root)?];
            return Ok(Self {
                root: root.to_path_buf(),
                scenes,
            });
        }
        let entries = std::fs::read_dir(root).map_err(|e| ScanError::io(root, e))?;
        let mut dirs = Vec::new();
        for e in entries {
            let e = e.map_err(|e| ScanError::io(root, e))?;
            if e.path().is_dir() {
                dirs.push(e.file_name().to_string_lossy().into_owned());
            }
        }
        dirs.sort();
        let mut scenes = Vec::new();
        for name in &dirs {
            let dir = root.join(name);
            if let Some(base) = name.strip_suffix("-evaluation") {
                if dirs.iter().any(|d| d == base) {
                    continue; // read with its fragment folder
                }
                if has_fragments(&dir)? && dir.join("gt.log").is_file() {
                    scenes.push(Scene::open(base, &dir, &dir)?);
                    continue;
                }
                return Err(layout(format!(
                    "{name}/ has no fragment folder {base}/ beside it"
                )));
            }
            let eval = root.join(format!("{name}-evaluation"));
            let gt_dir = if dir.join("gt.log").is_file() {
                dir.clone()
            } else if eval.join("gt.log").is_file() {
                eval
            } else if has_fragments(&dir)? {
                return Err(layout(format!(
                    "{name}/ has fragments but no gt.log (nor {name}-evaluation/gt.log)"
                )));
            } else {
                continue; // not a scene folder
            };
            scenes.push(Scene::open(name, &dir, &gt_dir)?);
        }
        if scenes.is_empty() {
            return Err(layout(
                "no scene folders (with cloud_bin_<i> fragments and gt.log)".into(),
            ));
        }
        Ok(Self {
            root: root.to_path_buf(),
            scenes,
        })
    }

    /// Gt files and fragments under separate roots (e.g. Predator's
    /// `benchmarks/3DLoMatch/<scene>/gt.log` with fragments in
    /// `<fragments_root>/<scene>/`): every folder of `gt_root` that holds a
    /// `gt.log` is a scene.
    pub fn open_split(fragments_root: impl AsRef<Path>, gt_root: impl AsRef<Path>) -> Result<Self> {
        let (frag_root, gt_root) = (fragments_root.as_ref(), gt_root.as_ref());
        let entries = std::fs::read_dir(gt_root).map_err(|e| ScanError::io(gt_root, e))?;
        let mut names = Vec::new();
        for e in entries {
            let e = e.map_err(|e| ScanError::io(gt_root, e))?;
            if e.path().join("gt.log").is_file() {
                names.push(e.file_name().to_string_lossy().into_owned());
            }
        }
        names.sort();
        if names.is_empty() {
            return Err(ScanError::BadLayout {
                path: gt_root.to_path_buf(),
                msg: "no scene folder with a gt.log".into(),
            });
        }
        let scenes = names
            .iter()
            .map(|n| Scene::open(n, &frag_root.join(n), &gt_root.join(n)))
            .collect::<Result<_>>()?;
        Ok(Self {
            root: frag_root.to_path_buf(),
            scenes,
        })
    }

    /// All pairs of all scenes.
    pub fn num_pairs(&self) -> usize {
        self.scenes.iter().map(|s| s.pairs.len()).sum()
    }

    /// Fails on the first pair whose target or source fragment is missing.
    pub fn check_fragments(&self) -> Result<()> {
        for s in &self.scenes {
            for p in &s.pairs {
                s.fragment_path(p.target)?;
                s.fragment_path(p.source)?;
            }
        }
        Ok(())
    }
}

/// Whether `dir` holds any `cloud_bin_*` file.
fn has_fragments(dir: &Path) -> Result<bool> {
    let entries = std::fs::read_dir(dir).map_err(|e| ScanError::io(dir, e))?;
    for e in entries {
        let e = e.map_err(|e| ScanError::io(dir, e))?;
        if e.file_name().to_string_lossy().starts_with("cloud_bin_") {
            return Ok(true);
        }
    }
    Ok(false)
}
