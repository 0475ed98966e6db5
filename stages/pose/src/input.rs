//! Checks on the correspondences every estimator runs first.

use d3former_common::Correspondences;

use crate::error::PoseError;

/// Column lengths agree, coordinates are finite, weights are finite and >= 0, and there
/// are at least `needed` correspondences.
pub(crate) fn validate(
    corr: &Correspondences,
    estimator: &'static str,
    needed: usize,
) -> Result<(), PoseError> {
    let n = corr.src.len();
    let columns = [
        ("src/tgt", corr.tgt.len()),
        ("src/weights", corr.weights.len()),
        ("src/patch", corr.patch.len()),
    ];
    for (what, len) in columns {
        if len != n {
            return Err(PoseError::LengthMismatch {
                what,
                len_a: n,
                len_b: len,
            });
        }
    }
    if n < needed {
        return Err(PoseError::TooFewPoints {
            estimator,
            needed,
            got: n,
        });
    }
    for (what, pts) in [("src", &corr.src), ("tgt", &corr.tgt)] {
        if let Some(index) = pts.iter().position(|p| !p.iter().all(|x| x.is_finite())) {
            return Err(PoseError::NonFinitePoint { what, index });
        }
    }
    if let Some(index) = corr.weights.iter().position(|w| !w.is_finite() || *w < 0.0) {
        return Err(PoseError::InvalidWeight {
            index,
            value: corr.weights[index],
        });
    }
    Ok(())
}
