use super::residual::{Problem, State, observations, tangent_basis};
use super::*;
use crate::{Distortion, Intrinsics, LandmarkScheme, MeasureConfig, measure, tilted};
use nalgebra::{SymmetricEigen, Vector2, Vector5};
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

fn pose(position: [f64; 3], axis: [f64; 3]) -> DroguePose {
    DroguePose::new(Vector3::from(position), Vector3::from(axis)).unwrap()
}

/// Exact landmarks of `truth` and the starts from equation 11's measurement of them.
fn scene(
    camera: &Camera,
    truth: &DroguePose,
) -> (Vec<Point2<f64>>, Vec<Point2<f64>>, Vec<DroguePose>) {
    let g = DrogueGeometry::default();
    let image = truth
        .project(camera, &g, LandmarkScheme::MajorAxis)
        .unwrap();
    let m = measure(
        camera,
        &g,
        &MeasureConfig::default(),
        &image.landmarks,
        &image.bbox,
    )
    .unwrap();
    (
        image.landmarks.inner().to_vec(),
        image.landmarks.outer().to_vec(),
        joint_starts(&m, &g),
    )
}

fn fit(
    camera: &Camera,
    hub: &[Point2<f64>],
    rim: &[Point2<f64>],
    starts: &[DroguePose],
) -> Result<JointFit> {
    fit_joint(
        camera,
        &DrogueGeometry::default(),
        hub,
        rim,
        starts,
        &JointFitConfig::default(),
    )
}

fn assert_exact(fit: &JointFit, truth: &DroguePose) {
    let range = truth.position.norm();
    assert!(
        (fit.position - truth.position).norm() < 1e-9 * range,
        "position {:?} vs {:?}",
        fit.position,
        truth.position
    );
    assert!(
        (fit.axis - truth.axis).norm() < 1e-9,
        "axis {:?} vs {:?}",
        fit.axis,
        truth.axis
    );
}

fn distorted_camera() -> Camera {
    Camera::new(
        Intrinsics {
            fx: 1400.0,
            fy: 1390.0,
            cx: 650.0,
            cy: 470.0,
        },
        Some(Distortion {
            k1: -0.28,
            k2: 0.09,
            p1: 8e-4,
            p2: -5e-4,
            k3: -0.01,
        }),
    )
    .unwrap()
}

#[test]
fn jacobian_matches_central_differences() {
    let camera = distorted_camera();
    let g = DrogueGeometry::default();
    let truth = pose([0.4, -0.3, 6.0], [0.5, 0.2, -1.0]);
    let hub = truth
        .inner_circle(&g)
        .project_points(&camera, 7, 0.3)
        .unwrap();
    let rim = truth
        .outer_circle(&g)
        .project_points(&camera, 9, 0.1)
        .unwrap();
    let problem = Problem::new(
        observations(&camera, &hub, 0).unwrap(),
        observations(&camera, &rim, 7).unwrap(),
        &camera,
        &g,
    );
    // Away from the truth, so that the residuals (and the second term of ∇r) are not zero.
    let state = State::from_pose(&pose([0.43, -0.28, 6.3], [0.45, 0.25, -1.0]));
    let tangent = tangent_basis(&state.axis);
    let (mut r, mut j) = (Vec::new(), Vec::new());
    assert!(problem.linearise(&state, &tangent, &mut r, &mut j));
    let mut plain = Vec::new();
    assert!(problem.residuals(&state, &mut plain));
    for (a, b) in r.iter().zip(&plain) {
        assert!((a - b).abs() < 1e-12 * a.abs().max(1.0));
    }
    assert!(r.iter().all(|v| v.abs() > 1e-3));
    for a in 0..PARAMETERS {
        let h = 1e-6;
        let mut step = Vector5::zeros();
        step[a] = h;
        let (mut plus, mut minus) = (Vec::new(), Vec::new());
        assert!(problem.residuals(&state.stepped(&step, &tangent), &mut plus));
        assert!(problem.residuals(&state.stepped(&(-step), &tangent), &mut minus));
        for i in 0..r.len() {
            let numeric = (plus[i] - minus[i]) / (2.0 * h);
            let scale = j.iter().map(|row| row[a].abs()).fold(0.0, f64::max);
            assert!(
                (numeric - j[i][a]).abs() < 1e-6 * scale,
                "point {i} parameter {a}: analytic {} numeric {numeric}",
                j[i][a]
            );
        }
    }
}

/// Every output finite, both covariances symmetric, the position's positive definite and
/// the axis's positive semi-definite of rank 2 with the axis in its null space.
fn assert_sound(fit: &JointFit) {
    let scalars = [fit.sigma_px, fit.cost];
    let values = fit
        .position
        .iter()
        .chain(fit.axis.iter())
        .chain(fit.covariance.iter())
        .chain(fit.axis_covariance.iter())
        .chain(scalars.iter());
    for v in values {
        assert!(v.is_finite(), "{fit:?}");
    }
    assert!((fit.axis.norm() - 1.0).abs() < 1e-12);
    for m in [&fit.covariance, &fit.axis_covariance] {
        assert!((m - m.transpose()).norm() <= 1e-15 * m.norm());
    }
    let position = SymmetricEigen::new(fit.covariance).eigenvalues;
    assert!(position.iter().all(|v| *v > 0.0), "{position:?}");
    let axis = SymmetricEigen::new(fit.axis_covariance).eigenvalues;
    let largest = axis.iter().fold(0.0f64, |a, v| a.max(*v));
    let mut sorted: Vec<f64> = axis.iter().copied().collect();
    sorted.sort_by(f64::total_cmp);
    assert!(
        sorted[0].abs() <= 1e-9 * largest && sorted[1] > 1e-6 * largest,
        "{axis:?}"
    );
    assert!((fit.axis_covariance * fit.axis).norm() <= 1e-9 * largest);
    assert!(fit.sigma_px >= JointFitConfig::default().min_sigma_px);
}

fn tilted_pose(position: [f64; 3], tilt_deg: f64, azimuth_deg: f64) -> DroguePose {
    let centre = Vector3::from(position);
    let axis = tilted(
        &-centre.normalize(),
        tilt_deg.to_radians(),
        azimuth_deg.to_radians(),
    );
    DroguePose::new(centre, axis).unwrap()
}

fn jitter(rng: &mut ChaCha8Rng, points: &[Point2<f64>], sigma: f64) -> Vec<Point2<f64>> {
    let normal = Normal::new(0.0, sigma).unwrap();
    points
        .iter()
        .map(|p| p + Vector2::new(normal.sample(rng), normal.sample(rng)))
        .collect()
}

#[test]
fn exact_landmarks_give_the_exact_pose_from_both_branches() {
    let camera = Camera::platform_default();
    for truth in [
        pose(
            [0.4, -0.3, 10.0],
            [25f64.to_radians().sin(), 0.0, -25f64.to_radians().cos()],
        ),
        pose([-0.5, 0.2, 5.0], [0.5, 0.3, -1.0]),
        pose([1.0, 0.8, 20.0], [-0.2, 0.6, -1.0]),
        pose([0.1, 0.1, 3.0], [0.7, -0.2, -1.0]),
    ] {
        let (hub, rim, starts) = scene(&camera, &truth);
        assert_eq!(starts.len(), 2);
        // The coaxial pair first, then the other branch; and the other way round.
        let swapped = [starts[1], starts[0]];
        for (order, right) in [(&starts[..], 0), (&swapped[..], 1)] {
            let both = fit(&camera, &hub, &rim, order).unwrap();
            assert_exact(&both, &truth);
            assert_sound(&both);
            assert_eq!(both.best_start, right);
            assert_eq!(both.mode, JointFitMode::Both);
            assert!(both.converged && both.iterations <= 3, "{both:?}");
            assert!(both.hub.unwrap().rms_px < 1e-9 && both.rim.unwrap().rms_px < 1e-9);
            assert_eq!(
                (both.hub.unwrap().points, both.rim.unwrap().points),
                (16, 32)
            );
            assert_eq!(both.branch_margin, Some(BRANCH_MARGIN_CAP), "{both:?}");
        }
        // From the wrong branch alone the fit settles in a distinct, clearly worse
        // minimum: the best of the two is what finds the truth.
        let wrong = fit(&camera, &hub, &rim, &starts[1..]).unwrap();
        assert!((wrong.position - truth.position).norm() > 0.05, "{wrong:?}");
        assert!(wrong.hub.unwrap().rms_px > 1.0, "{wrong:?}");
        assert_eq!(wrong.branch_margin, None);
    }
}

#[test]
fn a_perturbed_start_converges_to_the_exact_pose() {
    let camera = Camera::platform_default();
    let truth = pose([-0.3, 0.25, 7.0], [0.35, -0.2, -1.0]);
    let (hub, rim, _) = scene(&camera, &truth);
    for (dp, tilt_deg) in [(0.03, 5.0f64), (0.08, 10.0), (-0.05, 8.0)] {
        let start = DroguePose::new(
            truth.position * (1.0 + dp) + Vector3::new(0.05, -0.04, 0.0),
            tilted(&truth.axis, tilt_deg.to_radians(), 1.0),
        )
        .unwrap();
        let f = fit(&camera, &hub, &rim, &[start]).unwrap();
        assert_exact(&f, &truth);
        assert_sound(&f);
        assert!(f.iterations <= 15, "{f:?}");
    }
}

#[test]
fn a_distorted_camera_gives_the_exact_pose() {
    let camera = distorted_camera();
    let g = DrogueGeometry::default();
    for truth in [
        pose([0.6, 0.4, 4.0], [-0.3, -0.2, -1.0]),
        pose([-1.2, -0.9, 6.0], [0.4, 0.1, -1.0]),
    ] {
        let (hub, rim, starts) = scene(&camera, &truth);
        let f = fit(&camera, &hub, &rim, &starts).unwrap();
        assert_exact(&f, &truth);
        assert_sound(&f);
        // Any number of points sampled on the circles, seen through the lens.
        let hub = truth
            .inner_circle(&g)
            .project_points(&camera, 41, 0.2)
            .unwrap();
        let rim = truth
            .outer_circle(&g)
            .project_points(&camera, 97, 0.7)
            .unwrap();
        let f = fit(&camera, &hub, &rim, &starts).unwrap();
        assert_exact(&f, &truth);
        assert_eq!((f.hub.unwrap().points, f.rim.unwrap().points), (41, 97));
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Exact landmarks of any pose in view: the fit from equation 11's starts is exact.
    #[test]
    fn exact_landmarks_round_trip(
        z in 2.5..25.0f64,
        fu in -0.4..0.4f64,
        fv in -0.3..0.3f64,
        tilt in 0.0..50.0f64,
        azimuth in 0.0..360.0f64,
    ) {
        let camera = Camera::platform_default();
        let truth = tilted_pose([fu * z, fv * z, z], tilt, azimuth);
        let (hub, rim, starts) = scene(&camera, &truth);
        let f = fit(&camera, &hub, &rim, &starts).unwrap();
        prop_assert!((f.position - truth.position).norm() < 1e-9 * z, "{f:?} vs {truth:?}");
        prop_assert!((f.axis - truth.axis).norm() < 1e-9, "{f:?} vs {truth:?}");
        assert_sound(&f);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    /// Noise, outliers and dropped points anywhere: an error or a sound fit, never a
    /// panic or a NaN.
    #[test]
    fn noisy_input_gives_a_sound_fit_or_an_error(
        z in 2.5..25.0f64,
        fu in -0.4..0.4f64,
        fv in -0.3..0.3f64,
        tilt in 0.0..60.0f64,
        azimuth in 0.0..360.0f64,
        sigma in 0.05..3.0f64,
        outliers in 0usize..8,
        hub_kept in 0usize..17,
        seed in 0u64..1000,
    ) {
        let camera = Camera::platform_default();
        let truth = tilted_pose([fu * z, fv * z, z], tilt, azimuth);
        let (hub, rim, starts) = scene(&camera, &truth);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let hub = jitter(&mut rng, &hub[..hub_kept], sigma);
        let mut rim = jitter(&mut rng, &rim, sigma);
        for p in rim.iter_mut().take(outliers) {
            *p += Vector2::new(25.0, -15.0);
        }
        match fit(&camera, &hub, &rim, &starts) {
            Ok(f) => {
                assert_sound(&f);
                let expected = if hub_kept >= 5 { JointFitMode::Both } else { JointFitMode::RimOnly };
                prop_assert_eq!(f.mode, expected);
            }
            Err(e) => prop_assert!(
                matches!(e, GeometryError::SingularNormalMatrix(_) | GeometryError::NotConverged { .. }),
                "{e}"
            ),
        }
    }
}

/// The covariance against the spread of 1000 noisy repeats of one frame (Gaussian pixel
/// noise, seeded): per axis, in total, as the mean NEES, and for the axis.
#[test]
fn covariance_matches_monte_carlo() {
    let camera = Camera::platform_default();
    let truth = tilted_pose([0.3, -0.2, 8.0], 25.0, 40.0);
    let (hub, rim, _) = scene(&camera, &truth);
    let sigma = 0.5;
    let repeats = 1000;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (mut positions, mut axes) = (Vec::new(), Vec::new());
    let (mut predicted, mut predicted_axis) = (Matrix3::zeros(), Matrix3::zeros());
    let (mut nees, mut sigma_sum) = (0.0, 0.0);
    for _ in 0..repeats {
        let (h, r) = (jitter(&mut rng, &hub, sigma), jitter(&mut rng, &rim, sigma));
        let f = fit(&camera, &h, &r, &[truth]).unwrap();
        let e = f.position - truth.position;
        nees += e.dot(&(f.covariance.try_inverse().unwrap() * e));
        predicted += f.covariance;
        predicted_axis += f.axis_covariance;
        sigma_sum += f.sigma_px;
        positions.push(f.position);
        axes.push(f.axis);
    }
    let n = repeats as f64;
    let spread = |v: &[Vector3<f64>]| {
        let mean = v.iter().sum::<Vector3<f64>>() / n;
        let cov = v
            .iter()
            .map(|p| (p - mean) * (p - mean).transpose())
            .sum::<Matrix3<f64>>();
        (mean, cov / (n - 1.0))
    };
    let (mean, sample) = spread(&positions);
    let (_, sample_axis) = spread(&axes);
    predicted /= n;
    predicted_axis /= n;
    let (nees, sigma_mean) = (nees / n, sigma_sum / n);
    let ratios: Vec<f64> = (0..3).map(|i| predicted[(i, i)] / sample[(i, i)]).collect();
    let trace = predicted.trace() / sample.trace();
    let axis_trace = predicted_axis.trace() / sample_axis.trace();
    eprintln!(
        "monte carlo ({repeats} repeats, σ = {sigma} px): predicted/sample variance x {:.3} \
         y {:.3} z {:.3}, trace {trace:.3}, axis trace {axis_trace:.3}, mean NEES {nees:.3}, \
         mean σ̂ {sigma_mean:.4} px, bias {:.2e} m (sd z {:.2e} m)",
        ratios[0],
        ratios[1],
        ratios[2],
        (mean - truth.position).norm(),
        sample[(2, 2)].sqrt()
    );
    for r in ratios.iter().chain([trace, axis_trace].iter()) {
        assert!((r - 1.0).abs() < 0.15, "ratio {r}");
    }
    assert!((nees / 3.0 - 1.0).abs() < 0.15, "mean NEES {nees}");
    assert!(
        (sigma_mean / sigma - 1.0).abs() < 0.05,
        "mean σ̂ {sigma_mean}"
    );
}

#[test]
fn a_hub_with_two_points_gives_a_rim_only_fit() {
    let camera = Camera::platform_default();
    let truth = pose([0.2, 0.1, 6.0], [0.3, -0.4, -1.0]);
    let (hub, rim, starts) = scene(&camera, &truth);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (hub, rim) = (jitter(&mut rng, &hub, 0.3), jitter(&mut rng, &rim, 0.3));
    let joint = fit(&camera, &hub, &rim, &starts).unwrap();
    let alone = fit(&camera, &hub[..2], &rim, &starts).unwrap();
    assert_eq!(alone.mode, JointFitMode::RimOnly);
    assert!(alone.hub.is_none() && alone.rim.unwrap().points == 32);
    assert_sound(&alone);
    assert!((alone.position - truth.position).norm() < 0.1, "{alone:?}");
    // One conic fixes the pose less well than two; and its two branches fit equally.
    assert!(alone.covariance.trace() > 1.5 * joint.covariance.trace());
    assert!(alone.branch_margin.unwrap() < 1.5, "{alone:?}");
    // The same with the rim: the hub alone, its axis facing the camera.
    let hub_only = fit(&camera, &hub, &rim[..4], &starts).unwrap();
    assert_eq!(hub_only.mode, JointFitMode::HubOnly);
    assert!(hub_only.rim.is_none() && hub_only.axis.dot(&hub_only.position) < 0.0);
    assert_sound(&hub_only);
    assert!(
        (hub_only.position - truth.position).norm() < 0.3,
        "{hub_only:?}"
    );
}

#[test]
fn degenerate_points_are_errors_or_leave_their_circle_out() {
    let camera = Camera::platform_default();
    let truth = pose([0.2, 0.1, 6.0], [0.3, -0.4, -1.0]);
    let (hub, rim, starts) = scene(&camera, &truth);
    let same = |n: usize| vec![Point2::new(600.0, 400.0); n];
    let line = |n: usize| -> Vec<Point2<f64>> {
        (0..n)
            .map(|i| Point2::new(500.0 + 3.0 * i as f64, 300.0 + 2.0 * i as f64))
            .collect()
    };
    for (h, r) in [
        (same(16), same(32)),
        (line(16), line(32)),
        (same(16), line(32)),
    ] {
        assert_eq!(
            fit(&camera, &h, &r, &starts),
            Err(GeometryError::CollinearPoints)
        );
    }
    assert!(matches!(
        fit(&camera, &hub[..3], &rim[..4], &starts),
        Err(GeometryError::TooFewPoints { needed: 5, got: 3 })
    ));
    assert!(matches!(
        fit(&camera, &[], &[], &starts),
        Err(GeometryError::TooFewPoints { .. })
    ));
    // One degenerate circle is left out.
    let f = fit(&camera, &line(16), &rim, &starts).unwrap();
    assert_eq!(f.mode, JointFitMode::RimOnly);
    assert_sound(&f);
    let f = fit(&camera, &hub, &same(32), &starts).unwrap();
    assert_eq!(f.mode, JointFitMode::HubOnly);
    assert_sound(&f);
}

#[test]
fn a_non_finite_point_is_an_error() {
    let camera = Camera::platform_default();
    let truth = pose([0.2, 0.1, 6.0], [0.3, -0.4, -1.0]);
    let (hub, mut rim, starts) = scene(&camera, &truth);
    rim[3].x = f64::NAN;
    assert!(matches!(
        fit(&camera, &hub, &rim, &starts),
        Err(GeometryError::NonFinitePoint { index: 19, .. })
    ));
    let mut hub = hub;
    rim[3].x = 100.0;
    hub[0].y = f64::INFINITY;
    assert!(matches!(
        fit(&camera, &hub, &rim, &starts),
        Err(GeometryError::NonFinitePoint { index: 0, .. })
    ));
}

#[test]
fn an_unobservable_tilt_is_an_error_not_a_huge_covariance() {
    // One circle exactly head-on on the optical axis: its image does not change to first
    // order with the tilt, so the normal matrix is singular.
    let camera = Camera::platform_default();
    let truth = pose([0.0, 0.0, 8.0], [0.0, 0.0, -1.0]);
    let (hub, rim, starts) = scene(&camera, &truth);
    match fit(&camera, &hub, &rim[..2], &starts) {
        Err(GeometryError::SingularNormalMatrix(_)) => {}
        other => panic!("{other:?}"),
    }
    // Both circles fix the tilt head-on too (the rim's centre moves with it).
    let f = fit(&camera, &hub, &rim, &starts).unwrap();
    assert_exact(&f, &truth);
    assert_sound(&f);
}

#[test]
fn bad_starts_and_non_convergence_are_errors() {
    let camera = Camera::platform_default();
    let g = DrogueGeometry::default();
    let truth = pose([0.2, 0.1, 6.0], [0.3, -0.4, -1.0]);
    let (hub, rim, starts) = scene(&camera, &truth);
    assert!(matches!(
        fit(&camera, &hub, &rim, &[]),
        Err(GeometryError::InconsistentParameters(_))
    ));
    let behind = DroguePose {
        position: Vector3::new(0.0, 0.0, -5.0),
        axis: Vector3::z(),
    };
    let nan = DroguePose {
        position: Vector3::new(f64::NAN, 0.0, 5.0),
        axis: Vector3::z(),
    };
    for start in [behind, nan] {
        assert!(matches!(
            fit(&camera, &hub, &rim, &[start]),
            Err(GeometryError::InconsistentParameters(_))
        ));
        // A bad start beside a good one is skipped.
        assert_exact(
            &fit(&camera, &hub, &rim, &[start, starts[0]]).unwrap(),
            &truth,
        );
    }
    let far = DroguePose::new(truth.position * 1.3, tilted(&truth.axis, 0.3, 0.0)).unwrap();
    let once = JointFitConfig {
        max_iterations: 1,
        ..Default::default()
    };
    assert!(matches!(
        fit_joint(&camera, &g, &hub, &rim, &[far], &once),
        Err(GeometryError::NotConverged { iterations: 1, .. })
    ));
    let accept = JointFitConfig {
        accept_unconverged: true,
        ..once
    };
    let f = fit_joint(&camera, &g, &hub, &rim, &[far], &accept).unwrap();
    assert!(!f.converged && f.iterations == 1);
    assert_sound(&f);
}

#[test]
fn huber_resists_outliers_that_pull_least_squares() {
    let camera = Camera::platform_default();
    let g = DrogueGeometry::default();
    let truth = pose([0.3, -0.1, 9.0], [0.25, 0.3, -1.0]);
    let (hub, rim, starts) = scene(&camera, &truth);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (hub, mut rim) = (jitter(&mut rng, &hub, 0.3), jitter(&mut rng, &rim, 0.3));
    // Four neighbouring rim landmarks 12 px outwards (an occluding hose, say).
    let centre = rim.iter().map(|p| p.coords).sum::<Vector2<f64>>() / rim.len() as f64;
    for p in &mut rim[5..9] {
        let out = (p.coords - centre).normalize();
        *p += out * 12.0;
    }
    let huber = fit(&camera, &hub, &rim, &starts).unwrap();
    let squared = JointFitConfig {
        loss: RobustLoss::Squared,
        ..Default::default()
    };
    let plain = fit_joint(&camera, &g, &hub, &rim, &starts, &squared).unwrap();
    let error = |f: &JointFit| (f.position - truth.position).norm();
    assert!(
        error(&huber) < 0.5 * error(&plain),
        "{} vs {}",
        error(&huber),
        error(&plain)
    );
    assert!(huber.rim.unwrap().inliers <= 28 && huber.hub.unwrap().inliers >= 10);
    assert!(
        huber.sigma_px < 0.6 && plain.sigma_px > 1.0,
        "{} {}",
        huber.sigma_px,
        plain.sigma_px
    );
    assert_eq!(plain.threshold_px, None);
    assert_eq!(plain.rim.unwrap().inliers, 32);
    assert_sound(&huber);
    assert_sound(&plain);
    // A fixed threshold does as well.
    let fixed = JointFitConfig {
        loss: RobustLoss::HuberFixed { threshold_px: 1.0 },
        ..Default::default()
    };
    let f = fit_joint(&camera, &g, &hub, &rim, &starts, &fixed).unwrap();
    assert_eq!(f.threshold_px, Some(1.0));
    assert!(error(&f) < 0.5 * error(&plain));
}

#[test]
fn starts_come_from_either_circle_when_one_is_missing() {
    let camera = Camera::platform_default();
    let g = DrogueGeometry::default();
    let truth = pose([0.2, 0.1, 6.0], [0.3, -0.4, -1.0]);
    let image = truth
        .project(&camera, &g, LandmarkScheme::MajorAxis)
        .unwrap();
    let config = MeasureConfig {
        min_semi_minor_px: 30.0,
        ..Default::default()
    };
    let m = measure(&camera, &g, &config, &image.landmarks, &image.bbox).unwrap();
    assert!(m.inner.is_err());
    let starts = joint_starts(&m, &g);
    assert_eq!(starts.len(), 2);
    let nearest = starts
        .iter()
        .map(|s| (s.position - truth.position).norm())
        .fold(f64::MAX, f64::min);
    assert!(nearest < 1e-8);
    // Head-on the two candidates coincide: one start.
    let head_on = pose([0.0, 0.0, 8.0], [0.0, 0.0, -1.0]);
    let (_, _, starts) = scene(&camera, &head_on);
    assert_eq!(starts.len(), 1);
}

#[test]
fn config_is_validated_field_by_field() {
    let base = JointFitConfig::default();
    let cases: [(JointFitConfig, &str); 7] = [
        (
            JointFitConfig {
                max_iterations: 0,
                ..base
            },
            "max_iterations",
        ),
        (
            JointFitConfig {
                tolerance: f64::NAN,
                ..base
            },
            "tolerance",
        ),
        (
            JointFitConfig {
                loss: RobustLoss::Huber { k: 0.0 },
                ..base
            },
            "loss.huber.k",
        ),
        (
            JointFitConfig {
                loss: RobustLoss::HuberFixed {
                    threshold_px: f64::INFINITY,
                },
                ..base
            },
            "loss.huber_fixed.threshold_px",
        ),
        (
            JointFitConfig {
                min_sigma_px: 0.0,
                ..base
            },
            "min_sigma_px",
        ),
        (
            JointFitConfig {
                min_points_per_circle: 2,
                ..base
            },
            "min_points_per_circle",
        ),
        (
            JointFitConfig {
                min_reciprocal_condition: 1.0,
                ..base
            },
            "min_reciprocal_condition",
        ),
    ];
    for (config, field) in cases {
        match config.validate() {
            Err(GeometryError::InvalidParameter { name, .. }) => assert_eq!(name, field),
            other => panic!("{field}: {other:?}"),
        }
        let camera = Camera::platform_default();
        let truth = pose([0.2, 0.1, 6.0], [0.3, -0.4, -1.0]);
        let (hub, rim, starts) = scene(&camera, &truth);
        let g = DrogueGeometry::default();
        assert!(fit_joint(&camera, &g, &hub, &rim, &starts, &config).is_err());
    }
    assert_eq!(JointFitMode::Both.to_string(), "both");
    assert_eq!(JointFitMode::HubOnly.name(), "hub-only");
}

#[cfg(feature = "serde")]
#[test]
fn config_serde_round_trip_defaults_and_unknown_fields() {
    let config = JointFitConfig {
        loss: RobustLoss::HuberFixed { threshold_px: 2.0 },
        max_iterations: 12,
        ..Default::default()
    };
    let json = serde_json::to_string(&config).unwrap();
    assert_eq!(
        serde_json::from_str::<JointFitConfig>(&json).unwrap(),
        config
    );
    let partial: JointFitConfig =
        serde_json::from_str(r#"{"loss": {"huber": {"k": 2.0}}}"#).unwrap();
    assert_eq!(
        partial,
        JointFitConfig {
            loss: RobustLoss::Huber { k: 2.0 },
            ..Default::default()
        }
    );
    let squared: JointFitConfig = serde_json::from_str(r#"{"loss": "squared"}"#).unwrap();
    assert_eq!(squared.loss, RobustLoss::Squared);
    assert_eq!(
        serde_json::from_str::<JointFitConfig>("{}").unwrap(),
        JointFitConfig::default()
    );
    assert!(serde_json::from_str::<JointFitConfig>(r#"{"max_iteration": 3}"#).is_err());
    assert!(serde_json::from_str::<JointFitConfig>(r#"{"loss": {"huber": {"c": 1.0}}}"#).is_err());
    // The result serialises too (for the measurement lines).
    let camera = Camera::platform_default();
    let truth = pose([0.2, 0.1, 6.0], [0.3, -0.4, -1.0]);
    let (hub, rim, starts) = scene(&camera, &truth);
    let f = fit(&camera, &hub, &rim, &starts).unwrap();
    let back: JointFit = serde_json::from_str(&serde_json::to_string(&f).unwrap()).unwrap();
    assert_eq!(back.mode, f.mode);
    assert!((back.position - f.position).norm() < 1e-12);
}
