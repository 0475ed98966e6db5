//! Which host runs which stage process, and which channels therefore cross hosts.
//!
//! The pipeline TOML places a stage with `host = "NAME"` (all its replicas) or
//! `hosts = ["b", "c"]` (replica `r` on `hosts[r % len]`); unplaced stages run on the
//! launcher's host (`host` at the top level, default `local`). The source and the sink
//! stay there: they read the input and write the results. A channel whose producers and
//! consumers are on different hosts gets a link-out on every producing host and a link-in
//! on every consuming host for each other producing host ([`super::link`]).

use std::collections::{BTreeMap, BTreeSet};

use d3former_msg::StageId;

use super::config::PipelineConfig;
use super::dag::{self, stages_for};
use super::link::LinkEnd;

/// One stage process: stage, replica index, replica count.
pub type ProcRef = (StageId, usize, usize);

/// Producers and consumers of every data channel of a method (the control channels, the
/// sink's `done` and the supervisor's `control`, never leave the launcher's host).
pub fn channels(
    method: d3former_model::Method,
) -> &'static [(&'static str, &'static [StageId], &'static [StageId])] {
    use d3former_model::Method;
    use StageId::*;
    match method {
        Method::Fpfh => &[
            (dag::CLOUDS, &[Source], &[Describe]),
            (dag::PAIRS, &[Source], &[Match]),
            (dag::FEATURES, &[Describe], &[Match]),
            (dag::CORR, &[Match], &[Pose]),
            (dag::RESULTS, &[Pose], &[Sink]),
        ],
        Method::Learned => &[
            (dag::CLOUDS, &[Source], &[Backbone]),
            (dag::PAIRS, &[Source], &[Fedl]),
            (dag::BACKBONE, &[Backbone], &[Fedl, Rkdl]),
            (dag::FEDL, &[Fedl], &[Rkdl]),
            (dag::CORR, &[Rkdl], &[Pose]),
            (dag::RESULTS, &[Pose], &[Sink]),
        ],
    }
}

/// Where every stage process of a run goes.
#[derive(Clone, Debug, PartialEq)]
pub struct Placement {
    /// The launcher's host.
    pub home: String,
    /// Host -> its stage processes, in start order.
    pub procs: BTreeMap<String, Vec<ProcRef>>,
    /// Host -> its link ends.
    pub links: BTreeMap<String, Vec<LinkEnd>>,
}

impl Placement {
    pub fn of(cfg: &PipelineConfig) -> anyhow::Result<Placement> {
        let home = cfg.host.clone();
        let mut procs: BTreeMap<String, Vec<ProcRef>> = BTreeMap::new();
        procs.entry(home.clone()).or_default();
        let mut hosts_of: BTreeMap<StageId, BTreeSet<String>> = BTreeMap::new();
        for &stage in stages_for(cfg.method) {
            let sc = cfg.stage(stage.name());
            // By cloud id (describe, backbone) or by pair id (match, fedl: `PairJoin`).
            let replicable = matches!(
                stage,
                StageId::Describe | StageId::Backbone | StageId::Match | StageId::Fedl
            );
            let replicas = if replicable { sc.replicas.max(1) } else { 1 };
            let hosts: Vec<String> = match (&sc.host, sc.hosts.is_empty()) {
                (Some(_), false) => {
                    anyhow::bail!("stage {}: give host or hosts, not both", stage.name())
                }
                (Some(h), true) => vec![h.clone()],
                (None, false) => sc.hosts.clone(),
                (None, true) => vec![home.clone()],
            };
            if matches!(stage, StageId::Source | StageId::Sink) && hosts != [home.clone()] {
                anyhow::bail!(
                    "stage {} reads the input / writes the results: it runs on the launcher's host {home:?}",
                    stage.name()
                );
            }
            for replica in 0..replicas {
                let host = &hosts[replica % hosts.len()];
                procs
                    .entry(host.clone())
                    .or_default()
                    .push((stage, replica, replicas));
                hosts_of.entry(stage).or_default().insert(host.clone());
            }
        }
        let mut links: BTreeMap<String, Vec<LinkEnd>> = BTreeMap::new();
        for (channel, producers, consumers) in channels(cfg.method) {
            let on = |stages: &[StageId]| -> BTreeSet<String> {
                stages
                    .iter()
                    .flat_map(|s| hosts_of.get(s).into_iter().flatten().cloned())
                    .collect()
            };
            let (from, to) = (on(producers), on(consumers));
            for p in &from {
                if to.iter().any(|c| c != p) {
                    links.entry(p.clone()).or_default().push(LinkEnd::Out {
                        channel: channel.to_string(),
                    });
                }
                for c in to.iter().filter(|c| *c != p) {
                    links.entry(c.clone()).or_default().push(LinkEnd::In {
                        channel: channel.to_string(),
                        from: p.clone(),
                    });
                }
            }
        }
        Ok(Placement { home, procs, links })
    }

    /// The hosts other than the launcher's.
    pub fn remote_hosts(&self) -> impl Iterator<Item = &String> {
        self.procs.keys().filter(move |h| **h != self.home)
    }

    pub fn is_single_host(&self) -> bool {
        self.procs.len() == 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use d3former_model::Method;

    fn cfg(toml: &str) -> PipelineConfig {
        toml::from_str(toml).unwrap()
    }

    #[test]
    fn unplaced_stages_stay_home_and_need_no_link() {
        let p = Placement::of(&cfg("method = \"learned\"")).unwrap();
        assert!(p.is_single_host());
        assert_eq!(p.procs["local"].len(), 6);
        assert!(p.links.is_empty());
    }

    #[test]
    fn a_remote_fedl_gets_its_inputs_linked_in_and_its_output_linked_out() {
        let p = Placement::of(&cfg("method = \"learned\"\n[stages.fedl]\nhost = \"b\"\n")).unwrap();
        assert_eq!(p.procs["b"], vec![(StageId::Fedl, 0, 1)]);
        let ins = |ch: &str, from: &str| LinkEnd::In {
            channel: ch.into(),
            from: from.into(),
        };
        let out = |ch: &str| LinkEnd::Out { channel: ch.into() };
        assert_eq!(
            p.links["b"],
            vec![ins("pairs", "local"), ins("backbone", "local"), out("fedl")]
        );
        assert_eq!(
            p.links["local"],
            vec![out("pairs"), out("backbone"), ins("fedl", "b")]
        );
    }

    #[test]
    fn replicas_spread_over_hosts_and_the_source_stays_home() {
        let p = Placement::of(&cfg(
            "method = \"learned\"\nhost = \"a\"\n[stages.backbone]\nreplicas = 3\nhosts = [\"b\", \"c\"]\n",
        ))
        .unwrap();
        assert_eq!(
            p.procs["b"],
            vec![(StageId::Backbone, 0, 3), (StageId::Backbone, 2, 3)]
        );
        assert_eq!(p.procs["c"], vec![(StageId::Backbone, 1, 3)]);
        // backbone made on b and c, used on a (fedl, rkdl): b and c link out, a links in twice.
        let a_ins: Vec<_> = p.links["a"]
            .iter()
            .filter(|e| matches!(e, LinkEnd::In { channel, .. } if channel == "backbone"))
            .collect();
        assert_eq!(a_ins.len(), 2);
        let err = Placement::of(&cfg("[stages.sink]\nhost = \"b\"\n"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("sink"), "{err}");
        assert_eq!(channels(Method::Fpfh).len(), 5);
    }
}
