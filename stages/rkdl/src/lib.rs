//! d3former rkdl stage.
