use super::*;
use crate::testutil::{random_points, random_pose};
use d3former_common::cloud::transform_point;
use d3former_common::metrics::rre_deg;

#[test]
fn recovers_exact_pose_from_clean_points() {
    for seed in 0..5 {
        let t_gt = random_pose(seed, 2.0);
        let src = random_points(seed + 100, 50, 1.0);
        let tgt: Vec<_> = src.iter().map(|p| transform_point(&t_gt, p)).collect();
        let est = weighted_svd(&src, &tgt, None).unwrap();
        // f32 storage of the targets limits the agreement to ~1e-7 per coordinate.
        assert!(
            (est - t_gt).abs().max() < 1e-6,
            "seed {seed}: {est} vs {t_gt}"
        );
    }
}

#[test]
fn weights_select_the_consistent_subset() {
    let t_gt = random_pose(7, 1.0);
    let src = random_points(8, 40, 1.0);
    let mut tgt: Vec<_> = src.iter().map(|p| transform_point(&t_gt, p)).collect();
    let mut w = vec![1.0f32; 40];
    for i in 30..40 {
        tgt[i] = [5.0, -3.0, i as f32];
        w[i] = 0.0;
    }
    let est = weighted_svd(&src, &tgt, Some(&w)).unwrap();
    assert!((est - t_gt).abs().max() < 1e-6);
    let unweighted = weighted_svd(&src, &tgt, None).unwrap();
    assert!(rre_deg(&unweighted, &t_gt) > 1.0);
}

#[test]
fn reflection_is_never_returned() {
    // Planar points: H has rank 2, det(V U^T) may be -1 without the correction. The
    // targets are the unit square in z = 0 mirrored in x, which a half turn about y fits too.
    let src = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]].map(|[x, y]| [x, y, 0.0]);
    let tgt = src.map(|[x, y, z]| [-x, y, z]);
    let est = weighted_svd(&src, &tgt, None).unwrap();
    let det = est.fixed_view::<3, 3>(0, 0).determinant();
    assert!((det - 1.0).abs() < 1e-9);
}

#[test]
fn degenerate_inputs_are_errors() {
    let p = [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [2.0, 0.0, 1.0]];
    assert!(matches!(
        weighted_svd(&p[..2], &p[..2], None),
        Err(PoseError::TooFewPoints { got: 2, .. })
    ));
    assert!(matches!(
        weighted_svd(&p, &p[..2], None),
        Err(PoseError::LengthMismatch { .. })
    ));
    let collinear = [
        [0.0, 0.0, 0.0],
        [0.1, 0.2, 0.3],
        [0.3, 0.6, 0.9],
        [1.0, 2.0, 3.0],
    ];
    assert!(matches!(
        weighted_svd(&collinear, &collinear, None),
        Err(PoseError::Degenerate { .. })
    ));
    let coincident = [[1.0, 2.0, 3.0]; 5];
    assert!(matches!(
        weighted_svd(&coincident, &coincident, None),
        Err(PoseError::Degenerate { .. })
    ));
    assert!(matches!(
        weighted_svd(&p, &p, Some(&[0.0, 0.0, 0.0])),
        Err(PoseError::ZeroWeights { .. })
    ));
    assert!(matches!(
        weighted_svd(&p, &p, Some(&[1.0, -1.0, 1.0])),
        Err(PoseError::InvalidWeight { index: 1, .. })
    ));
    assert!(matches!(
        weighted_svd(&p, &p, Some(&[1.0, f32::NAN, 1.0])),
        Err(PoseError::InvalidWeight { index: 1, .. })
    ));
    let mut nan = p;
    nan[2][1] = f32::NAN;
    assert!(matches!(
        weighted_svd(&nan, &p, None),
        Err(PoseError::NonFinitePoint {
            what: "src",
            index: 2
        })
    ));
    assert!(matches!(
        weighted_svd(&p, &nan, None),
        Err(PoseError::NonFinitePoint {
            what: "tgt",
            index: 2
        })
    ));
    // Two non-zero weights leave only a segment: degenerate.
    let q = [p[0], p[1], p[2], [0.0, 3.0, 1.0]];
    assert!(matches!(
        weighted_svd(&q, &q, Some(&[1.0, 1.0, 0.0, 0.0])),
        Err(PoseError::Degenerate { .. })
    ));
}
