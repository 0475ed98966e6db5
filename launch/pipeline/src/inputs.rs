//! Turning `--input SRC` into a [`Plan`]: a 3DMatch root or scene, a KITTI root, a pair
//! folder (`target*` + `source*` files), a folder of scans (consecutive pairs: stream mode,
//! each cloud shared by two pairs), or an MCAP file (consecutive pairs of its clouds).

use std::cmp::Ordering;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use d3former_common::io::{KittiBenchmark, ThreeDMatchBenchmark};

use super::mcap_io::index_mcap;
use super::spec::{CloudRef, CloudSource, InputOptions, PairRef, Plan};

/// Scan files of a folder: what `read_cloud` reads, less `.txt` (a folder's `.txt` files
/// are poses, notes or transforms far more often than clouds; name one as a file instead).
const SCAN_EXTS: [&str; 10] = [
    "ply", "pcd", "npy", "bin", "xyz", "xyzn", "pts", "las", "laz", "e57",
];

/// The plan for `input`; `kitti_split` picks `pairs_<split>.txt` of a KITTI root.
pub fn plan_for(input: &Path, kitti_split: &str) -> anyhow::Result<Plan> {
    plan_for_with(input, kitti_split, &InputOptions::default())
}

/// [`plan_for`] with MCAP topics and the NaN policy.
pub fn plan_for_with(input: &Path, kitti_split: &str, opts: &InputOptions) -> anyhow::Result<Plan> {
    let mut plan = plan_input(input, kitti_split, &opts.topics)?;
    plan.strict = opts.strict;
    Ok(plan)
}

fn plan_input(input: &Path, kitti_split: &str, topics: &[String]) -> anyhow::Result<Plan> {
    if !topics.is_empty() && !is_mcap(input) {
        bail!("{}: --topic is for an .mcap input", input.display());
    }
    if input.is_file() {
        if is_mcap(input) {
            return mcap_plan(input, topics);
        }
        bail!(
            "{}: expected a folder (3DMatch, KITTI, pair or scans) or an .mcap file",
            input.display()
        );
    }
    if !input.is_dir() {
        bail!("{}: no such file or folder", input.display());
    }
    if input.join("sequences").is_dir() {
        return kitti_plan(input, kitti_split);
    }
    if input.join("gt.log").is_file() || has_scene_subfolder(input) {
        return threedmatch_plan(input);
    }
    let scans = scan_files(input)?;
    let find = |prefix: &str| {
        scans
            .iter()
            .find(|p| file_name(p).starts_with(prefix))
            .cloned()
    };
    if let (Some(target), Some(source)) = (find("target"), find("source")) {
        let scene = file_name(input);
        let clouds = vec![cloud(&target), cloud(&source)];
        return Ok(Plan {
            clouds,
            pairs: vec![PairRef {
                scene,
                target: 0,
                source: 1,
            }],
            stream: false,
            strict: false,
        });
    }
    if scans.len() < 2 {
        bail!(
            "{}: need at least two scans ({}) for a pair, found {}",
            input.display(),
            SCAN_EXTS.join(", "),
            scans.len()
        );
    }
    let scene = file_name(input);
    let clouds: Vec<CloudRef> = scans.iter().map(|p| cloud(p)).collect();
    let pairs = (1..clouds.len())
        .map(|i| PairRef {
            scene: scene.clone(),
            target: i - 1,
            source: i,
        })
        .collect();
    Ok(Plan {
        clouds,
        pairs,
        stream: true,
        strict: false,
    })
}

fn is_mcap(p: &Path) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn cloud(path: &Path) -> CloudRef {
    let name = path
        .file_stem()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    CloudRef {
        name,
        source: CloudSource::File(path.to_path_buf()),
        stamp_ns: None,
    }
}

fn scan_files(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("list {}", dir.display()))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.is_file()
                && p.extension()
                    .and_then(|e| e.to_str())
                    .is_some_and(|e| SCAN_EXTS.iter().any(|x| e.eq_ignore_ascii_case(x)))
        })
        .collect();
    // Natural order (cloud_bin_2 before cloud_bin_10), as a scan stream is numbered.
    files.sort_by(|a, b| natural_cmp(&file_name(a), &file_name(b)).then_with(|| a.cmp(b)));
    Ok(files)
}

/// Compares names by runs of digits (as numbers) and other text (as text).
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (mut a, mut b) = (a.as_bytes(), b.as_bytes());
    loop {
        match (a.first(), b.first()) {
            (None, None) => return Ordering::Equal,
            (None, Some(_)) => return Ordering::Less,
            (Some(_), None) => return Ordering::Greater,
            (Some(x), Some(y)) if x.is_ascii_digit() && y.is_ascii_digit() => {
                let (da, ra) = split_digits(a);
                let (db, rb) = split_digits(b);
                // Leading zeros do not change the number: shorter (trimmed) is smaller, then
                // by digits; the same number with more zero padding goes after.
                let (za, zb) = (trim_zeros(da), trim_zeros(db));
                let ord = za
                    .len()
                    .cmp(&zb.len())
                    .then_with(|| za.cmp(zb))
                    .then_with(|| da.len().cmp(&db.len()));
                if ord != Ordering::Equal {
                    return ord;
                }
                (a, b) = (ra, rb);
            }
            (Some(x), Some(y)) => {
                if x != y {
                    return x.cmp(y);
                }
                (a, b) = (&a[1..], &b[1..]);
            }
        }
    }
}

fn split_digits(s: &[u8]) -> (&[u8], &[u8]) {
    let n = s.iter().take_while(|c| c.is_ascii_digit()).count();
    s.split_at(n)
}

fn trim_zeros(s: &[u8]) -> &[u8] {
    let n = s.iter().take_while(|&&c| c == b'0').count();
    &s[n..]
}

fn has_scene_subfolder(dir: &Path) -> bool {
    std::fs::read_dir(dir)
        .map(|d| d.flatten().any(|e| e.path().join("gt.log").is_file()))
        .unwrap_or(false)
}

/// A plan of file pairs, each file listed once however many pairs use it.
#[derive(Default)]
struct FilePlan {
    clouds: Vec<CloudRef>,
    index: BTreeMap<PathBuf, usize>,
    pairs: Vec<PairRef>,
}

impl FilePlan {
    /// Adds a cloud once per path; returns its index.
    fn cloud(&mut self, path: PathBuf, name: String) -> usize {
        *self.index.entry(path.clone()).or_insert_with(|| {
            self.clouds.push(CloudRef {
                name,
                ..cloud(&path)
            });
            self.clouds.len() - 1
        })
    }

    /// Adds the pair of two files, each given as (path, name).
    fn pair(&mut self, scene: String, target: (PathBuf, String), source: (PathBuf, String)) {
        let target = self.cloud(target.0, target.1);
        let source = self.cloud(source.0, source.1);
        self.pairs.push(PairRef {
            scene,
            target,
            source,
        });
    }

    fn finish(self) -> Plan {
        Plan {
            clouds: self.clouds,
            pairs: self.pairs,
            stream: false,
            strict: false,
        }
    }
}

fn threedmatch_plan(root: &Path) -> anyhow::Result<Plan> {
    let bench = ThreeDMatchBenchmark::open(root)
        .with_context(|| format!("open 3DMatch layout {}", root.display()))?;
    let mut plan = FilePlan::default();
    for scene in &bench.scenes {
        for p in &scene.pairs {
            let name = |i: usize| format!("cloud_bin_{i}");
            plan.pair(
                scene.name.clone(),
                (scene.fragment_path(p.target)?, name(p.target)),
                (scene.fragment_path(p.source)?, name(p.source)),
            );
        }
    }
    Ok(plan.finish())
}

fn kitti_plan(root: &Path, split: &str) -> anyhow::Result<Plan> {
    let bench = KittiBenchmark::open(root, split)
        .with_context(|| format!("open KITTI layout {} (split {split})", root.display()))?;
    let mut plan = FilePlan::default();
    for p in &bench.pairs {
        let file = |frame: usize| {
            let name = format!("{:02}/{:06}", p.seq, frame);
            (bench.velodyne_path(p.seq, frame), name)
        };
        plan.pair(format!("{:02}", p.seq), file(p.target), file(p.source));
    }
    Ok(plan.finish())
}

/// Consecutive pairs of each topic's clouds (a scan stream per topic, in log-time order).
fn mcap_plan(path: &Path, topics: &[String]) -> anyhow::Result<Plan> {
    let found = index_mcap(path, topics)?;
    let mut clouds = Vec::new();
    let mut pairs = Vec::new();
    let mut last: BTreeMap<String, usize> = BTreeMap::new();
    for (index, m) in found.iter().enumerate() {
        let topic = m.raw.channel.topic.clone();
        clouds.push(CloudRef {
            name: m.name(),
            source: CloudSource::Mcap {
                path: path.to_path_buf(),
                index,
                topics: topics.to_vec(),
            },
            stamp_ns: Some(m.raw.log_time),
        });
        if let Some(prev) = last.insert(topic.clone(), index) {
            pairs.push(PairRef {
                scene: topic,
                target: prev,
                source: index,
            });
        }
    }
    if pairs.is_empty() {
        bail!(
            "{}: need at least two point-cloud messages on one topic, found {} (topics {:?})",
            path.display(),
            found.len(),
            last.keys().collect::<Vec<_>>()
        );
    }
    // One topic: a scan stream whose trajectory is written; several: one chain each.
    let stream = last.len() == 1;
    Ok(Plan {
        clouds,
        pairs,
        stream,
        strict: false,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scans_folder_gives_consecutive_pairs_and_a_pair_folder_one_pair() {
        let dir = std::env::temp_dir().join(format!("d3former-inputs-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for n in ["b.ply", "a.ply", "c.npy", "notes.txt"] {
            std::fs::write(dir.join(n), b"").unwrap();
        }
        let plan = plan_for(&dir, "test").unwrap();
        let names: Vec<&str> = plan.clouds.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["a", "b", "c"]);
        assert_eq!(
            plan.pairs
                .iter()
                .map(|p| (p.target, p.source))
                .collect::<Vec<_>>(),
            [(0, 1), (1, 2)]
        );
        assert_eq!(plan.uses(1, |_| true), 2);
        std::fs::remove_dir_all(&dir).unwrap();
        let real = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../../shared/data/real/3dmatch-redkitchen-0-6");
        if real.is_dir() {
            let plan = plan_for(&real, "test").unwrap();
            assert_eq!(plan.pairs.len(), 1);
            assert_eq!(plan.clouds[plan.pairs[0].target].name, "target_cloud_bin_0");
        }
    }
}
