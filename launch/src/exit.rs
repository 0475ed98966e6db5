//! Exit-code policy: every command returns `anyhow::Result`; the error decides the code.
//!
//! - [`RegistrationFailed`] anywhere in the chain -> exit 1 (inputs were fine, no pose found);
//! - anything else (bad files, bad arguments) -> exit 2.

use std::fmt;

/// The inputs were valid but no transform could be estimated; the message says why.
#[derive(Debug)]
pub struct RegistrationFailed(pub String);

impl fmt::Display for RegistrationFailed {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "registration failed: {}", self.0)
    }
}

impl std::error::Error for RegistrationFailed {}

/// The process exit code for an error.
pub fn exit_code(err: &anyhow::Error) -> i32 {
    if err.chain().any(|e| e.is::<RegistrationFailed>()) {
        1
    } else {
        2
    }
}

/// Prints the error and its causes to stderr, once.
pub fn report(err: &anyhow::Error) {
    eprintln!("error: {err}");
    for cause in err.chain().skip(1) {
        eprintln!("  caused by: {cause}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn registration_failures_exit_1_and_the_rest_exit_2() {
        let failed = anyhow::Error::new(RegistrationFailed("too few correspondences".into()))
            .context("pair 0-6");
        assert_eq!(exit_code(&failed), 1);
        let bad = anyhow::anyhow!("truncated file");
        assert_eq!(exit_code(&bad), 2);
    }
}
