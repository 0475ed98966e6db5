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
    // `downcast_ref` also finds a `RegistrationFailed` added with `.context(..)`, which the
    // chain shows only as anyhow's private wrapper.
    if err.downcast_ref::<RegistrationFailed>().is_some()
        || err.chain().any(|e| e.is::<RegistrationFailed>())
    {
        1
    } else {
        2
    }
}

/// The messages of the error chain, outermost first, without repeats: many errors print
/// their source inside their own message (`reading X: <io error>`), so a cause whose text
/// the message before it already contains is left out.
pub fn messages(err: &anyhow::Error) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for cause in err.chain() {
        let text = cause.to_string();
        if out.last().is_some_and(|prev| prev.contains(&text)) {
            continue;
        }
        out.push(text);
    }
    out
}

/// The whole error on one line (`outer: cause: root`), as `register --json` and the Python
/// package report it.
pub fn one_line(err: &anyhow::Error) -> String {
    messages(err).join(": ")
}

/// Prints the error and its causes to stderr, each once.
pub fn report(err: &anyhow::Error) {
    let messages = messages(err);
    eprintln!("error: {}", messages[0]);
    for cause in &messages[1..] {
        eprintln!("  caused by: {cause}");
    }
}

/// The JSON object a command that prints JSON prints on stdout when it fails:
/// `{"error": "<message>", "causes": [...], "exit_code": 1 | 2}`.
pub fn error_json(err: &anyhow::Error) -> serde_json::Value {
    serde_json::json!({
        "error": one_line(err),
        "causes": messages(err),
        "exit_code": exit_code(err),
    })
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

    #[derive(Debug, thiserror::Error)]
    #[error("reading a.ply: {0}")]
    struct Wraps(#[source] std::io::Error);

    #[test]
    fn a_cause_that_its_message_already_shows_is_not_repeated() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let err = anyhow::Error::new(Wraps(io)).context("register a.ply -> b.ply");
        assert_eq!(
            messages(&err),
            ["register a.ply -> b.ply", "reading a.ply: no such file"]
        );
        assert_eq!(
            one_line(&err),
            "register a.ply -> b.ply: reading a.ply: no such file"
        );
        let v = error_json(&err);
        assert_eq!(v["exit_code"], 2);
        assert_eq!(v["causes"].as_array().unwrap().len(), 2);
    }
}
