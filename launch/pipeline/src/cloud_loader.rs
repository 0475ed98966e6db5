//! Loads the plan's clouds: scan files through `d3former_common::io::read_cloud_with`, MCAP
//! messages through [`super::mcap_io`] (the file is indexed once and its messages kept).

use std::collections::HashMap;
use std::path::PathBuf;

use anyhow::Context;
use d3former_common::io::{read_cloud_with, CloudReadOptions};
use d3former_common::PointCloud;

use super::mcap_io::{decode_message, index_mcap, CloudMessage};
use super::spec::{CloudSource, Plan};

pub struct CloudLoader {
    sources: Vec<CloudSource>,
    strict: bool,
    mcap: HashMap<PathBuf, Vec<CloudMessage>>,
}

impl CloudLoader {
    pub fn new(plan: &Plan) -> Self {
        CloudLoader {
            sources: plan.clouds.iter().map(|c| c.source.clone()).collect(),
            strict: plan.strict,
            mcap: HashMap::new(),
        }
    }

    pub fn load(&mut self, cloud: usize) -> anyhow::Result<PointCloud> {
        self.load_counted(cloud).map(|(c, _)| c)
    }

    /// The cloud and how many NaN / infinite points were dropped from it.
    pub fn load_counted(&mut self, cloud: usize) -> anyhow::Result<(PointCloud, usize)> {
        let source = self
            .sources
            .get(cloud)
            .with_context(|| format!("cloud {cloud} is not in the plan"))?;
        match source {
            CloudSource::File(path) => {
                let l = read_cloud_with(
                    path,
                    CloudReadOptions {
                        strict: self.strict,
                    },
                )
                .with_context(|| format!("read {}", path.display()))?;
                Ok((l.cloud, l.dropped_non_finite))
            }
            CloudSource::Mcap {
                path,
                index,
                topics,
            } => {
                if !self.mcap.contains_key(path) {
                    let messages = index_mcap(path, topics)?;
                    self.mcap.insert(path.clone(), messages);
                }
                let msg = self.mcap[path].get(*index).with_context(|| {
                    format!("{}: no point-cloud message {index}", path.display())
                })?;
                decode_message(path, msg, self.strict)
            }
        }
    }
}
