//! Loads the plan's clouds: scan files through `d3former_common::io::read_cloud`, MCAP
//! messages through [`super::mcap_io`] (the file is read once and kept).

use std::collections::HashMap;
use std::path::PathBuf;

use anyhow::Context;
use d3former_common::PointCloud;

use super::mcap_io::read_mcap_clouds;
use super::spec::{CloudSource, Plan};

pub struct CloudLoader {
    sources: Vec<CloudSource>,
    mcap: HashMap<PathBuf, Vec<(String, PointCloud)>>,
}

impl CloudLoader {
    pub fn new(plan: &Plan) -> Self {
        CloudLoader { sources: plan.clouds.iter().map(|c| c.source.clone()).collect(), mcap: HashMap::new() }
    }

    pub fn load(&mut self, cloud: usize) -> anyhow::Result<PointCloud> {
        let source = self.sources.get(cloud).with_context(|| format!("cloud {cloud} is not in the plan"))?;
        match source {
            CloudSource::File(path) => {
                d3former_common::io::read_cloud(path).with_context(|| format!("read {}", path.display()))
            }
            CloudSource::Mcap { path, index } => {
                if !self.mcap.contains_key(path) {
                    let clouds = read_mcap_clouds(path)?;
                    self.mcap.insert(path.clone(), clouds);
                }
                let clouds = &self.mcap[path];
                let (_, cloud) = clouds
                    .get(*index)
                    .with_context(|| format!("{}: no point-cloud message {index}", path.display()))?;
                Ok(cloud.clone())
            }
        }
    }
}
