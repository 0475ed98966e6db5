//! MCAP in and out (filled in below the pipeline core).

use std::path::Path;

use d3former_common::{PointCloud, Transform};

use super::spec::RunSpec;

pub fn read_mcap_clouds(path: &Path) -> anyhow::Result<Vec<(String, PointCloud)>> {
    anyhow::bail!("{}: MCAP input is not implemented yet", path.display())
}

pub fn write_results_mcap(path: &Path, _spec: &RunSpec, _transforms: &[(u64, Transform)]) -> anyhow::Result<()> {
    anyhow::bail!("{}: MCAP output is not implemented yet", path.display())
}
