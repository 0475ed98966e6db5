use super::*;
use crate::metrics::testutil::pose;

#[test]
fn pure_translation_error_of_10_cm_gives_001() {
    let gt = pose(
        Vector3::new(0.2, 1.0, 0.3),
        40.0,
        Vector3::new(1.0, -2.0, 0.5),
    );
    // Error in the source frame: est = gt * [I | (0.1, 0, 0)].
    let est = gt * pose(Vector3::z(), 0.0, Vector3::new(0.1, 0.0, 0.0));
    let info = Matrix6::identity() * 7.0;
    assert!((rmse2(&est, &gt, &info) - 0.01).abs() < 1e-12);
    assert!(rmse2_registered(&est, &gt, &info));
    // Any point set: Sigma's translation block is N I, so still |t|^2.
    let pts = [[1.0, 2.0, 3.0], [-1.0, 0.5, 2.0], [0.0, 0.0, 1.0]];
    let info = information_matrix(&pts);
    assert!((rmse2(&est, &gt, &info) - 0.01).abs() < 1e-12);
}

#[test]
fn information_matrix_entries_by_hand() {
    let info = information_matrix(&[[1.0, 2.0, 3.0]]);
    // A = [I | -[p]x], -[p]x = [[0, z, -y], [-z, 0, x], [y, -x, 0]].
    assert_eq!(info[(0, 0)], 1.0);
    assert_eq!(info[(0, 4)], 3.0);
    assert_eq!(info[(0, 5)], -2.0);
    assert_eq!(info[(1, 3)], -3.0);
    assert_eq!(info[(2, 3)], 2.0);
    // Lower-right block = |p|^2 I - p p^T.
    assert_eq!(info[(3, 3)], 14.0 - 1.0);
    assert_eq!(info[(3, 4)], -2.0);
    assert_eq!(info[(5, 5)], 14.0 - 9.0);
    assert_eq!(info, info.transpose());
}

#[test]
fn rotation_about_z_gives_quarter_mean_squared_displacement() {
    let pts: Vec<[f32; 3]> = vec![
        [1.0, 0.0, 0.0],
        [0.0, 2.0, 1.0],
        [-1.0, -1.0, 3.0],
        [0.5, 0.5, -2.0],
    ];
    let info = information_matrix(&pts);
    let theta = 5.0f64;
    let gt = pose(
        Vector3::new(1.0, 1.0, 0.0),
        25.0,
        Vector3::new(0.3, 0.2, 0.1),
    );
    let est = gt * pose(Vector3::z(), theta, Vector3::zeros());
    // Mean squared displacement of the points under the rotation error: r^2 = x^2 + y^2 =
    // 1, 4, 2, 0.5 -> mean 1.875; |R p - p|^2 = 4 sin^2(theta/2) r^2.
    let s = (theta.to_radians() / 2.0).sin();
    let msd = 4.0 * s * s * 1.875;
    let direct: f64 = pts
        .iter()
        .map(|p| {
            let q = crate::cloud::transform_point(&est, p);
            let g = crate::cloud::transform_point(&gt, p);
            (0..3)
                .map(|a| (q[a] as f64 - g[a] as f64).powi(2))
                .sum::<f64>()
        })
        .sum::<f64>()
        / 4.0;
    assert!((direct - msd).abs() < 1e-6);
    assert!((rmse2(&est, &gt, &info) - msd / 4.0).abs() < 1e-12);
}

#[test]
fn quaternion_sign_convention_w_nonnegative() {
    // 350 deg about z is -10 deg: q = (cos 5, 0, 0, -sin 5) once w >= 0.
    let r = Rotation3::from_axis_angle(&Vector3::z_axis(), 350f64.to_radians());
    let q = relative_quaternion_wxyz(r.matrix());
    let s5 = 5f64.to_radians().sin();
    assert!((q[0] - 5f64.to_radians().cos()).abs() < 1e-12 && (q[3] + s5).abs() < 1e-12);
    // A cross term between t_x and q_z sees the sign: e = (0.1, 0, 0, 0, 0, -sin 5).
    let mut info = Matrix6::identity();
    info[(0, 5)] = 0.5;
    info[(5, 0)] = 0.5;
    let est = pose(Vector3::z(), -10.0, Vector3::new(0.1, 0.0, 0.0));
    let expect = 0.01 + s5 * s5 - 0.1 * s5;
    assert!((rmse2(&est, &Transform::identity(), &info) - expect).abs() < 1e-12);
}

#[test]
fn bad_info_or_nan_is_never_registered() {
    let id = Transform::identity();
    assert_eq!(rmse2(&id, &id, &Matrix6::zeros()), f64::INFINITY);
    let mut nan = id;
    nan[(0, 3)] = f64::NAN;
    assert_eq!(rmse2(&nan, &id, &Matrix6::identity()), f64::INFINITY);
    assert!(!rmse2_registered(&nan, &id, &Matrix6::identity()));
    assert_eq!(rmse2(&id, &id, &Matrix6::identity()), 0.0);
}

/// A turned frame (RotatedMatch): the transformed information matrix equals the one built
/// from the moved points, and a translation error expressed in the turned frame scores
/// the same as in the original one.
#[test]
fn information_follows_a_moved_frame() {
    use crate::geometry::{centroid, transform_points, turn_about, uniform_rotation};
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let pts: Vec<[f32; 3]> = (0..500)
        .map(|_| {
            [
                rng.random_range(-1.0..3.0),
                rng.random_range(0.0..2.0),
                rng.random_range(1.0..4.0),
            ]
        })
        .collect();
    let info = information_matrix(&pts);
    let m = turn_about(&uniform_rotation(&mut rng), &centroid(&pts));
    let mut moved = pts.clone();
    transform_points(&m, &mut moved);
    let direct = information_matrix(&moved);
    let via = transform_information(&info, &m);
    for (a, b) in direct.iter().zip(via.iter()) {
        assert!((a - b).abs() <= 1e-6 * (1.0 + a.abs()), "{direct}\n{via}");
    }
    // A translation error is measured the same in both frames, exactly. (A rotation error
    // is not: the toolbox counts `q_xyz ~ w / 2`, a quarter of the rotational displacement,
    // against the full translation, so its number depends on where the frame's origin is.
    // `eval --rotate-source` therefore maps the estimate back to the unturned source frame
    // and scores it with the original gt.info.)
    let gt = pose(
        Vector3::new(0.3, 1.0, 0.2),
        40.0,
        Vector3::new(0.5, -0.2, 1.0),
    );
    let est = gt * pose(Vector3::z(), 0.0, Vector3::new(0.02, -0.05, 0.01));
    let m_inv = m.try_inverse().unwrap();
    let (e0, e1) = (
        rmse2(&est, &gt, &info),
        rmse2(&(est * m_inv), &(gt * m_inv), &via),
    );
    assert!((e0 - e1).abs() < 1e-9 * e0, "{e0} vs {e1}");
    // Mapping the turned estimate back gives the original number exactly.
    assert!((rmse2(&(est * m_inv * m), &gt, &info) - e0).abs() < 1e-9 * e0);
}
