//! Removing what crashed pipelines left behind: the iceoryx2 files of every pipeline whose
//! launcher process is gone. Pipeline ids end in the launcher's pid (`p<pid>x<n>`,
//! `bench<pid>`, `t<pid>`), so a dead pid means nobody uses those files any more.

use d3former_msg::{pipeline_config, remove_pipeline_files};

/// The pid a pipeline id was made from.
pub fn pid_of(pipeline_id: &str) -> Option<i32> {
    let digits: String = pipeline_id
        .trim_start_matches(|c: char| c.is_ascii_alphabetic())
        .chars()
        .take_while(|c| c.is_ascii_digit())
        .collect();
    digits.parse().ok()
}

fn alive(pid: i32) -> bool {
    // SAFETY: signal 0 only checks that the process exists.
    let r = unsafe { libc::kill(pid, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// Removes the files of every pipeline whose launcher is dead; returns their ids.
pub fn clean_stale_pipelines() -> Vec<String> {
    let mut ids: Vec<String> = Vec::new();
    if let Ok(dir) = std::fs::read_dir(std::env::temp_dir().join("d3former-iox2")) {
        ids.extend(
            dir.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned()),
        );
    }
    if let Ok(dir) = std::fs::read_dir("/dev/shm") {
        for e in dir.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if let Some(rest) = name.strip_prefix("d3f_") {
                if let Some((id, _)) = rest.split_once('_') {
                    ids.push(id.to_string());
                }
            }
        }
    }
    ids.sort();
    ids.dedup();
    ids.retain(|id| pid_of(id).is_some_and(|pid| !alive(pid)) && pipeline_config(id).is_ok());
    for id in &ids {
        remove_pipeline_files(id);
    }
    ids
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pids_are_read_from_ids_and_our_own_is_alive() {
        assert_eq!(pid_of("p1234x2"), Some(1234));
        assert_eq!(pid_of("bench77"), Some(77));
        assert_eq!(pid_of("nodigits"), None);
        assert!(alive(std::process::id() as i32));
    }
}
