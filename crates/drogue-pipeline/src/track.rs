//! Tracking the drogue through a sequence (issue 7): detect in the first frame, then look
//! where the drogue is predicted to be, re-detect when that look fails, and smooth the 3-D
//! position with a constant-velocity Kalman filter that rejects outlying measurements.

use drogue_detect::Detector;
use drogue_geometry::nalgebra::{Matrix3, Matrix3x6, Matrix6, Vector3, Vector6};
use drogue_geometry::{BoundingBox, Camera};
use image::GrayImage;
use serde::{Deserialize, Serialize};

use crate::detect::{FinderWorkspace, Finding};
use crate::refinement::{Refinement, SquareRegion};
use crate::{Finder, FrameMeasurement};

/// Settings of the position filter.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    /// White-noise acceleration of the drogue across the line of sight, m/s² (its power
    /// spectral density is the square of this per second). Default 5: turbulence swings
    /// of about half a metre with periods down to a second, and the bow-wave jump.
    pub lateral_acceleration: f64,
    /// White-noise acceleration along the line of sight, m/s². Default 1: the receiver's
    /// closing speed changes smoothly.
    pub depth_acceleration: f64,
    /// Standard deviation of a measurement across the line of sight (X, Y) as a share of
    /// the distance Z. Default 0.008 (above the measured frame-to-frame scatter, since the
    /// error is correlated from frame to frame: docs/CHOICES.md).
    pub lateral_noise: f64,
    /// Standard deviation of a measurement along the line of sight as a share of Z.
    /// Default 0.02 (depth is what a monocular measurement knows least: docs/CHOICES.md).
    pub depth_noise: f64,
    /// Standard deviation of the unknown velocity when a track starts, m/s. Default 5 (the
    /// receiver closes at up to about 6 m/s).
    pub initial_speed: f64,
    /// A measurement whose squared Mahalanobis distance from the prediction exceeds this
    /// is an outlier and is not used. Default 16.27 (χ², 3 degrees of freedom, 0.1 %).
    pub gate: f64,
    /// After this many outliers in a row that lie on one constant-velocity path (a
    /// straight line in time fitted to them, its residuals within the gate per degree of
    /// freedom of their measurement noise), the filter restarts on that path: its position
    /// and velocity (the drogue really moved, e.g. under the bow wave, or the frames come
    /// at another rate than assumed; outliers that scatter are bad measurements, not a new
    /// path). Default 3. With 2, two outliers within the gate of each other restart it.
    pub restart_after_outliers: usize,
    /// The fastest the drogue may move relative to the camera, m/s: a run of outliers on a
    /// faster path is not a restart (a look that slid from the drogue onto a wing edge and
    /// on along it). Default 30 (the receiver closes at a few m/s; a folder of frames timed
    /// at a third of their real rate triples that).
    pub max_speed: f64,
    /// Use a measurement's own covariance (the joint fit's) as its noise where it has one,
    /// instead of `lateral_noise` and `depth_noise`. Default true.
    pub measured_covariance: bool,
    /// Added to a measured covariance in quadrature: a standard deviation, as a share of
    /// Z, for what the covariance does not know (the contours' own bias, the landmark
    /// network's). Default 0.002.
    pub covariance_floor: f64,
    /// Added likewise where the rim's points are the network's landmarks (the contour stage
    /// refused or skipped the rim): a share of Z. Default 0.01 (the network's 64 × 64 view
    /// puts such a rim 1–3 % off close up, where a measured covariance says less, and a
    /// filter that trusted them drifted there and then refused the good measurements that
    /// followed: docs/DETECTION.md).
    pub network_rim_floor: f64,
    /// How far the filter may raise its process noise (a factor on the accelerations'
    /// variances) when its innovations keep one sign: the drogue manoeuvres harder than
    /// the accelerations allow, or the frames come at a lower rate than their times say.
    /// The factor doubles on each measurement while the innovations' running mean
    /// (whitened, smoothed over about four frames) is beyond its 1 % bound, and falls back
    /// towards 1 by a fifth per measurement otherwise. Default 100; 1 keeps the noise fixed.
    pub max_agility: f64,
}

impl Default for FilterConfig {
    fn default() -> Self {
        Self {
            lateral_acceleration: 5.0,
            depth_acceleration: 1.0,
            lateral_noise: 0.008,
            depth_noise: 0.02,
            initial_speed: 5.0,
            gate: 16.27,
            restart_after_outliers: 3,
            max_speed: 30.0,
            measured_covariance: true,
            covariance_floor: 0.002,
            network_rim_floor: 0.01,
            max_agility: 100.0,
        }
    }
}

/// A measurement's innovation: its residual from the prediction, the inverse of the
/// residual's covariance, and the squared Mahalanobis distance.
struct Innovation {
    residual: Vector3<f64>,
    s_inv: Matrix3<f64>,
    d2: f64,
}

/// What the filter did with a measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FilterOutcome {
    /// The first measurement (or one after a restart) set the state.
    Started,
    /// Used; the squared Mahalanobis distance of the innovation.
    Accepted(f64),
    /// Rejected as an outlier; its squared Mahalanobis distance.
    Rejected(f64),
    /// Restarted from this measurement after repeated outliers.
    Restarted,
}

/// A constant-velocity Kalman filter on the drogue's position (state: position and
/// velocity in the camera frame).
#[derive(Debug, Clone, PartialEq)]
pub struct PositionFilter {
    config: FilterConfig,
    state: Option<(Vector6<f64>, Matrix6<f64>, f64)>,
    /// The current run of outliers (time, position, noise), oldest first, at most
    /// `restart_after_outliers` long: to tell a new path from scatter.
    outliers: Vec<(f64, Vector3<f64>, Matrix3<f64>)>,
    /// The factor on the process noise ([`FilterConfig::max_agility`]).
    agility: f64,
    /// The running mean of the whitened innovations.
    bias: Vector3<f64>,
}

/// The weight of the newest innovation in the running mean that tells a lagging filter.
const LAG_SMOOTHING: f64 = 0.25;
/// χ², 3 degrees of freedom, 1 %: the bound on the running mean's squared length, scaled to
/// unit variance.
const LAG_BOUND: f64 = 11.34;

impl PositionFilter {
    /// An empty filter.
    ///
    /// ```
    /// let f = drogue_pipeline::PositionFilter::new(Default::default());
    /// assert!(f.position().is_none());
    /// ```
    pub fn new(config: FilterConfig) -> Self {
        Self {
            config,
            state: None,
            outliers: Vec::new(),
            agility: 1.0,
            bias: Vector3::zeros(),
        }
    }

    /// Forget the state.
    ///
    /// ```
    /// use drogue_geometry::nalgebra::Vector3;
    /// let mut f = drogue_pipeline::PositionFilter::new(Default::default());
    /// f.update(0.0, &Vector3::new(0.0, 0.0, 10.0));
    /// f.reset();
    /// assert!(f.position().is_none());
    /// ```
    pub fn reset(&mut self) {
        self.state = None;
        self.outliers.clear();
        self.agility = 1.0;
        self.bias = Vector3::zeros();
    }

    /// The current position estimate.
    ///
    /// ```
    /// use drogue_geometry::nalgebra::Vector3;
    /// let mut f = drogue_pipeline::PositionFilter::new(Default::default());
    /// f.update(0.0, &Vector3::new(1.0, 0.0, 10.0));
    /// assert_eq!(f.position(), Some(Vector3::new(1.0, 0.0, 10.0)));
    /// ```
    pub fn position(&self) -> Option<Vector3<f64>> {
        self.state
            .as_ref()
            .map(|(x, _, _)| Vector3::new(x[0], x[1], x[2]))
    }

    /// The current velocity estimate, m/s.
    ///
    /// ```
    /// let f = drogue_pipeline::PositionFilter::new(Default::default());
    /// assert!(f.velocity().is_none());
    /// ```
    pub fn velocity(&self) -> Option<Vector3<f64>> {
        self.state
            .as_ref()
            .map(|(x, _, _)| Vector3::new(x[3], x[4], x[5]))
    }

    /// The time of the last prediction or update, seconds.
    ///
    /// ```
    /// let f = drogue_pipeline::PositionFilter::new(Default::default());
    /// assert!(f.time().is_none());
    /// ```
    pub fn time(&self) -> Option<f64> {
        self.state.as_ref().map(|s| s.2)
    }

    /// The position predicted for time `t` without changing the filter.
    ///
    /// ```
    /// use drogue_geometry::nalgebra::Vector3;
    /// let mut f = drogue_pipeline::PositionFilter::new(Default::default());
    /// f.update(0.0, &Vector3::new(0.0, 0.0, 10.0));
    /// f.update(0.1, &Vector3::new(0.0, 0.0, 9.9));
    /// assert!(f.predicted_position(0.2).unwrap().z < 9.9);
    /// ```
    pub fn predicted_position(&self, t: f64) -> Option<Vector3<f64>> {
        let (x, _, t0) = self.state.as_ref()?;
        let dt = (t - t0).max(0.0);
        Some(Vector3::new(
            x[0] + dt * x[3],
            x[1] + dt * x[4],
            x[2] + dt * x[5],
        ))
    }

    /// Advance the state to time `t` (no measurement).
    ///
    /// ```
    /// use drogue_geometry::nalgebra::Vector3;
    /// let mut f = drogue_pipeline::PositionFilter::new(Default::default());
    /// f.update(0.0, &Vector3::new(0.0, 0.0, 10.0));
    /// f.predict(0.5);
    /// assert_eq!(f.time(), Some(0.5));
    /// ```
    pub fn predict(&mut self, t: f64) {
        if let Some(predicted) = self.predicted_state(t) {
            self.state = Some((predicted.0, predicted.1, t));
        }
    }

    /// The filtered position's covariance (m², the state's 3 × 3 position block), once
    /// started.
    pub fn position_covariance(&self) -> Option<Matrix3<f64>> {
        self.state
            .as_ref()
            .map(|(_, p, _)| p.fixed_view::<3, 3>(0, 0).into_owned())
    }

    /// The state and covariance predicted for time `t` (no earlier than the state's).
    fn predicted_state(&self, t: f64) -> Option<(Vector6<f64>, Matrix6<f64>)> {
        let (lateral, along) = (
            self.agility * self.config.lateral_acceleration.powi(2),
            self.agility * self.config.depth_acceleration.powi(2),
        );
        let (x, p, t0) = self.state.as_ref()?;
        // Process noise across and along the line of sight to the drogue.
        let los = Vector3::new(x[0], x[1], x[2])
            .try_normalize(1e-9)
            .unwrap_or_else(Vector3::z);
        let q = Matrix3::identity() * lateral + los * los.transpose() * (along - lateral);
        let dt = (t - *t0).max(0.0);
        let mut f = Matrix6::identity();
        for i in 0..3 {
            f[(i, i + 3)] = dt;
        }
        // Discrete white-noise acceleration.
        let (dt2, dt3) = (dt * dt, dt * dt * dt);
        let mut noise = Matrix6::zeros();
        noise
            .fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(q * (dt3 / 3.0)));
        noise
            .fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(q * (dt2 / 2.0)));
        noise
            .fixed_view_mut::<3, 3>(3, 0)
            .copy_from(&(q * (dt2 / 2.0)));
        noise.fixed_view_mut::<3, 3>(3, 3).copy_from(&(q * dt));
        Some((f * x, f * p * f.transpose() + noise))
    }

    /// The squared Mahalanobis distance of a measured position `z` at time `t` from the
    /// filter's prediction, without using it (`None` with no track): above the gate,
    /// [`update`](Self::update) would reject it.
    ///
    /// ```
    /// use drogue_geometry::nalgebra::Vector3;
    /// let mut f = drogue_pipeline::PositionFilter::new(Default::default());
    /// assert!(f.distance(0.0, &Vector3::new(0.0, 0.0, 10.0)).is_none());
    /// f.update(0.0, &Vector3::new(0.0, 0.0, 10.0));
    /// let near = f.distance(0.033, &Vector3::new(0.0, 0.0, 10.01)).unwrap();
    /// let far = f.distance(0.033, &Vector3::new(3.0, 0.0, 10.0)).unwrap();
    /// assert!(near < 1.0 && far > 16.27);
    /// ```
    pub fn distance(&self, t: f64, z: &Vector3<f64>) -> Option<f64> {
        self.distance_with(t, z, None)
    }

    /// [`PositionFilter::distance`] of a measurement with its own covariance, as
    /// [`PositionFilter::update_with`] would weigh it.
    ///
    /// ```
    /// use drogue_geometry::nalgebra::{Matrix3, Vector3};
    /// let mut f = drogue_pipeline::PositionFilter::new(Default::default());
    /// f.update(0.0, &Vector3::new(0.0, 0.0, 10.0));
    /// let z = Vector3::new(0.3, 0.0, 10.0);
    /// let loose = f.distance_with(0.033, &z, Some(&(Matrix3::identity() * 1.0))).unwrap();
    /// assert!(loose < f.distance(0.033, &z).unwrap());
    /// ```
    pub fn distance_with(
        &self,
        t: f64,
        z: &Vector3<f64>,
        covariance: Option<&Matrix3<f64>>,
    ) -> Option<f64> {
        let (x, p) = self.predicted_state(t)?;
        Self::innovation(&x, &p, z, &self.noise_of(z, covariance)).map(|i| i.d2)
    }

    /// A measurement's noise: its own covariance plus the floor where it has a usable one
    /// (and the settings use it), else the fixed model.
    fn noise_of(&self, z: &Vector3<f64>, covariance: Option<&Matrix3<f64>>) -> Matrix3<f64> {
        let measured = covariance.filter(|c| {
            self.config.measured_covariance
                && c.iter().all(|v| v.is_finite())
                && c.cholesky().is_some()
        });
        match measured {
            Some(c) => {
                let floor = (self.config.covariance_floor * z.z.abs().max(0.1)).max(1e-4);
                c + Matrix3::identity() * floor * floor
            }
            None => self.measurement_noise(z),
        }
    }

    /// The innovation of measurement `z` (noise `r`) against state `x`, covariance `p`;
    /// `None` when its covariance is singular.
    fn innovation(
        x: &Vector6<f64>,
        p: &Matrix6<f64>,
        z: &Vector3<f64>,
        r: &Matrix3<f64>,
    ) -> Option<Innovation> {
        let h = Self::observation();
        let residual = z - h * x;
        let s_inv = (h * p * h.transpose() + r).try_inverse()?;
        let d2 = (residual.transpose() * s_inv * residual)[(0, 0)];
        Some(Innovation {
            residual,
            s_inv,
            d2,
        })
    }

    /// The measurement sees the position, not the velocity.
    fn observation() -> Matrix3x6<f64> {
        let mut h = Matrix3x6::zeros();
        for i in 0..3 {
            h[(i, i)] = 1.0;
        }
        h
    }

    /// The state (at the last outlier's time) of the constant-velocity path through the
    /// run of outliers, if they lie on one ([`FilterConfig::restart_after_outliers`]) no
    /// faster than [`FilterConfig::max_speed`]: a least-squares line in time per axis,
    /// accepted when its residuals' χ² (each in its measurement's noise) is within the
    /// gate per 3 degrees of freedom. One outlier is its own path (at rest, the velocity
    /// unknown); two must lie within the gate of each other (then at rest too: two points
    /// always make a line).
    fn path_of_outliers(&self) -> Option<(Vector6<f64>, Matrix6<f64>)> {
        let run = &self.outliers;
        let &(t_last, z_last, r_last) = run.last()?;
        let unknown_velocity = Matrix3::identity() * self.config.initial_speed.powi(2);
        let at_rest = |position: Vector3<f64>, r: Matrix3<f64>| {
            let mut p = Matrix6::zeros();
            p.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
            p.fixed_view_mut::<3, 3>(3, 3).copy_from(&unknown_velocity);
            let x = Vector6::new(position.x, position.y, position.z, 0.0, 0.0, 0.0);
            (x, p)
        };
        match run.len() {
            0 => return None,
            1 => return Some(at_rest(z_last, r_last)),
            2 => {
                let (_, a, ra) = run[0];
                let d = z_last - a;
                let d2 = (ra + r_last)
                    .try_inverse()
                    .map(|s| (d.transpose() * s * d)[(0, 0)])?;
                return (d2 <= self.config.gate).then(|| at_rest(z_last, r_last));
            }
            _ => {}
        }
        // x(t) = a + b (t − t_last): the normal equations' 2 × 2 matrix is the same for
        // every axis.
        let n = run.len() as f64;
        let (st, stt) = run.iter().fold((0.0, 0.0), |(s, ss), (t, _, _)| {
            let u = t - t_last;
            (s + u, ss + u * u)
        });
        let det = n * stt - st * st;
        if !(det > 1e-12) {
            return None;
        }
        let (sz, stz) = run.iter().fold(
            (Vector3::zeros(), Vector3::zeros()),
            |(s, ss), (t, z, _)| (s + z, ss + z * (t - t_last)),
        );
        let a = (sz * stt - stz * st) / det;
        let b = (stz * n - sz * st) / det;
        if !(b.norm() <= self.config.max_speed) {
            return None;
        }
        let chi2 = run.iter().try_fold(0.0, |acc, (t, z, r)| {
            let e = z - (a + b * (t - t_last));
            let r_inv = r.try_inverse()?;
            Some(acc + (e.transpose() * r_inv * e)[(0, 0)])
        })?;
        let dof = 3.0 * (n - 2.0);
        if !(chi2 <= self.config.gate * dof / 3.0) {
            return None;
        }
        // The line's covariance with the run's mean noise on every point.
        let r_mean = run.iter().fold(Matrix3::zeros(), |acc, (_, _, r)| acc + r) / n;
        let mut p = Matrix6::zeros();
        p.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(r_mean * (stt / det)));
        p.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(r_mean * (-st / det)));
        p.fixed_view_mut::<3, 3>(3, 0)
            .copy_from(&(r_mean * (-st / det)));
        p.fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&(r_mean * (n / det)));
        Some((Vector6::new(a.x, a.y, a.z, b.x, b.y, b.z), p))
    }

    fn measurement_noise(&self, z: &Vector3<f64>) -> Matrix3<f64> {
        let depth = z.z.abs().max(0.1);
        let lateral = (self.config.lateral_noise * depth).max(1e-3).powi(2);
        let along = (self.config.depth_noise * depth).max(1e-3).powi(2);
        // Along the line of sight, not the optical axis: rotate the diagonal.
        let los = z.normalize();
        Matrix3::identity() * lateral + los * los.transpose() * (along - lateral)
    }

    fn start(&mut self, t: f64, z: &Vector3<f64>) {
        let r = self.measurement_noise(z);
        let mut p = Matrix6::zeros();
        p.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
        // Unknown velocity.
        for i in 3..6 {
            p[(i, i)] = self.config.initial_speed.powi(2);
        }
        let x = Vector6::new(z.x, z.y, z.z, 0.0, 0.0, 0.0);
        self.state = Some((x, p, t));
        self.outliers.clear();
        self.agility = 1.0;
        self.bias = Vector3::zeros();
    }

    /// Predict to `t` and use the measured position `z` unless it is an outlier.
    ///
    /// ```
    /// use drogue_geometry::nalgebra::Vector3;
    /// use drogue_pipeline::{FilterOutcome, PositionFilter};
    /// let mut f = PositionFilter::new(Default::default());
    /// assert_eq!(f.update(0.0, &Vector3::new(0.0, 0.0, 10.0)), FilterOutcome::Started);
    /// assert!(matches!(f.update(0.033, &Vector3::new(0.0, 0.0, 10.01)), FilterOutcome::Accepted(_)));
    /// assert!(matches!(f.update(0.066, &Vector3::new(3.0, 0.0, 10.0)), FilterOutcome::Rejected(_)));
    /// ```
    pub fn update(&mut self, t: f64, z: &Vector3<f64>) -> FilterOutcome {
        self.update_with(t, z, None)
    }

    /// [`PositionFilter::update`] with the measurement's own covariance (m², e.g. the joint
    /// fit's) as its noise, plus the floor ([`FilterConfig::covariance_floor`]); without
    /// one, or one that is not finite and positive definite, the fixed noise model.
    ///
    /// ```
    /// use drogue_geometry::nalgebra::{Matrix3, Vector3};
    /// use drogue_pipeline::{FilterOutcome, PositionFilter};
    /// let tight = Matrix3::identity() * 1e-6;
    /// let (mut sure, mut unsure) = (PositionFilter::new(Default::default()), PositionFilter::new(Default::default()));
    /// for k in 0..30 {
    ///     let t = k as f64 / 30.0;
    ///     sure.update_with(t, &Vector3::new(0.0, 0.0, 10.0), Some(&tight));
    ///     unsure.update_with(t, &Vector3::new(0.0, 0.0, 10.0), None);
    /// }
    /// // A 25 cm jump is an outlier for millimetre-sure measurements, not for the fixed model's.
    /// let jump = Vector3::new(0.25, 0.0, 10.0);
    /// assert!(matches!(sure.update_with(1.0, &jump, Some(&tight)), FilterOutcome::Rejected(_)));
    /// assert!(matches!(unsure.update_with(1.0, &jump, None), FilterOutcome::Accepted(_)));
    /// let f = sure;
    /// assert!(f.position_covariance().unwrap()[(0, 0)] > 0.0);
    /// ```
    pub fn update_with(
        &mut self,
        t: f64,
        z: &Vector3<f64>,
        covariance: Option<&Matrix3<f64>>,
    ) -> FilterOutcome {
        if self.state.is_none() {
            self.start(t, z);
            return FilterOutcome::Started;
        }
        self.predict(t);
        let r = self.noise_of(z, covariance);
        let Some((x, p, _)) = self.state.as_mut() else {
            return FilterOutcome::Started;
        };
        let Some(Innovation {
            residual,
            s_inv,
            d2,
        }) = Self::innovation(x, p, z, &r)
        else {
            self.start(t, z);
            return FilterOutcome::Restarted;
        };
        if d2 > self.config.gate {
            let needed = self.config.restart_after_outliers.max(1);
            self.outliers.push((t, *z, r));
            if self.outliers.len() > needed {
                self.outliers.remove(0);
            }
            if self.outliers.len() >= needed {
                if let Some((x, p)) = self.path_of_outliers() {
                    self.state = Some((x, p, t));
                    self.outliers.clear();
                    self.bias = Vector3::zeros();
                    return FilterOutcome::Restarted;
                }
            }
            return FilterOutcome::Rejected(d2);
        }
        self.outliers.clear();
        let h = Self::observation();
        let k = *p * h.transpose() * s_inv;
        *x += k * residual;
        *p = (Matrix6::identity() - k * h) * *p;
        // Innovations that keep one sign: the motion model lags, so let it move more.
        if let Some(l) = s_inv.cholesky() {
            let whitened = l.l().transpose() * residual;
            self.bias = self.bias * (1.0 - LAG_SMOOTHING) + whitened * LAG_SMOOTHING;
            let scaled = self.bias.norm_squared() * (2.0 - LAG_SMOOTHING) / LAG_SMOOTHING;
            self.agility = if scaled > LAG_BOUND {
                (self.agility * 2.0).min(self.config.max_agility.max(1.0))
            } else {
                (self.agility * 0.8).max(1.0)
            };
        }
        FilterOutcome::Accepted(d2)
    }
}

/// How a frame was tracked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrackStatus {
    /// Found by the detector with no track before (the first frame, or after a restart).
    Detected,
    /// Measured where the track predicted it.
    Tracking,
    /// The look at the predicted place failed; the detector found it again.
    Redetected,
    /// Not measured in this frame.
    Lost,
}

impl TrackStatus {
    /// The status as printed (`tracking`, `re-detected`, …).
    ///
    /// ```
    /// assert_eq!(drogue_pipeline::TrackStatus::Redetected.name(), "re-detected");
    /// ```
    pub fn name(&self) -> &'static str {
        match self {
            TrackStatus::Detected => "detected",
            TrackStatus::Tracking => "tracking",
            TrackStatus::Redetected => "re-detected",
            TrackStatus::Lost => "lost",
        }
    }
}

/// Tracker settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackerConfig {
    /// The position filter.
    pub filter: FilterConfig,
    /// Refinement of a detector box (in a configuration file: the finder's own
    /// `refinement`, [`crate::FindConfig::tracker`]).
    #[serde(skip)]
    pub refinement: Refinement,
    /// Refinement of the box while tracking (the region detector's box, or the predicted
    /// one). Default: the detector's own chain (one refiner pass, two fine, two finer, the
    /// polish, the rim snap, washed-out canopies), so that a tracked frame is measured as
    /// well as a frame detected afresh (a shorter chain drifted: docs/DETECTION.md).
    pub track_refinement: Refinement,
    /// Check a doubtful tracked measurement by detecting afresh on the whole frame before
    /// it is reported ([`Recheck`]; `None`: never).
    pub recheck: Option<Recheck>,
    /// Where the previous frame's rim was refined in the image, start from it (moved by
    /// the prediction) with only the chain's precise end (the last refiner's passes, the
    /// polish and the snap), without the region look: the image's edge, not a network's
    /// box, fixed its scale, and a rim the contour stage refuses in this frame brings the
    /// recheck. Default true.
    pub from_refined_rim: bool,
    /// While tracking, the detector looks at the region around the predicted box on every
    /// this many frames (1: every frame; 0: never); the frames between start from the
    /// predicted box itself. Default 1.
    pub look_every: usize,
    /// The largest side, in downscaled pixels, at which the detector looks at the region
    /// around the predicted box: a larger region (a near, large drogue) is downscaled by
    /// more than the detector's own factor, so that its cost stays that of a small one.
    /// Default 128 (regions up to 512 pixels at the detector's 4×).
    pub region_input: f64,
    /// A gap between frames longer than this (seconds) restarts the track. Default 0.5.
    pub max_gap: f64,
    /// Frames without a measurement after which the filter is reset. Default 15.
    pub max_lost: usize,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            filter: FilterConfig::default(),
            refinement: Refinement::default(),
            track_refinement: Refinement {
                closer_look: None,
                coarse_retry: None,
                verification: None,
                ..Refinement::default()
            },
            recheck: Some(Recheck::default()),
            from_refined_rim: true,
            look_every: 1,
            region_input: 128.0,
            max_gap: 0.5,
            max_lost: 15,
        }
    }
}

/// When a tracked measurement is doubtful and the detector looks at the whole frame
/// before it is reported: its rim was large enough for the full-resolution contour stage
/// but the stage refused it (the tracked box is off the rim, or the region look boxed
/// something else), or the filter would reject it as an outlier. The fresh detection's
/// measurement replaces the tracked one when it has more contours refined, or as many
/// and the tracked one is an outlier while it is not; a fresh look that finds nothing
/// keeps the tracked one.
///
/// ```
/// use drogue_pipeline::FindConfig;
/// let c = FindConfig::from_json(r#"{"tracking": {"recheck": {"hub_refused": true}}}"#).unwrap();
/// let r = c.tracking.recheck.unwrap();
/// assert!(r.hub_refused && r.rim_refused && r.outlier);
/// let off = FindConfig::from_json(r#"{"tracking": {"recheck": null}}"#).unwrap();
/// assert!(off.tracking.recheck.is_none());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Recheck {
    /// Recheck when the rim contour was refused although its semi-minor axis is at least
    /// the contour stage's smallest (`contours.min_semi_minor_px`). Default true.
    pub rim_refused: bool,
    /// Recheck when the hub contour was refused likewise. Default false (close up the
    /// hub's edge is often refused in fresh detections too: the look would only cost).
    pub hub_refused: bool,
    /// Recheck when the filter would reject the measurement as an outlier. Default true.
    pub outlier: bool,
    /// After a recheck for a refused contour that the fresh detection did not win, this
    /// many frames are not rechecked for their contours (outliers still are): where the
    /// contour stage refuses the rim frame after frame (a noisy close-up edge), a fresh
    /// detection on each would cost its 15 ms for nothing. Default 0.
    pub contour_cooldown: usize,
    /// Where a measurement doubtful for a refused contour looks again ([`FreshLook`]);
    /// an outlier is always looked for on the whole frame. Default `region`.
    pub contour_look: FreshLook,
}

/// Where a doubtful tracked measurement is looked for again ([`Recheck::contour_look`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FreshLook {
    /// The detector's region look around the predicted box and the whole refinement
    /// chain, as a tracked frame without a refined rim before it (a few milliseconds);
    /// only where the tracked frame started from the previous frame's refined rim.
    Region,
    /// A detection on the whole frame ([`crate::Finder::find`], with the verifier: about
    /// 15 ms on one core).
    Frame,
    /// The region look first, then the whole frame if that was no better.
    RegionThenFrame,
}

impl Default for Recheck {
    fn default() -> Self {
        Self {
            rim_refused: true,
            hub_refused: false,
            outlier: true,
            contour_cooldown: 0,
            contour_look: FreshLook::Region,
        }
    }
}

/// Why a measurement the filter would reject is doubtful.
const FAR_FROM_PREDICTION: &str = "far from the track's prediction";

/// One tracked frame.
#[derive(Debug, Clone)]
pub struct TrackFrame {
    /// How the frame was tracked.
    pub status: TrackStatus,
    /// The box measured in (none when lost).
    pub bbox: Option<BoundingBox>,
    /// The detector's score when the detector ran and found the drogue.
    pub score: Option<f32>,
    /// The frame's own measurement.
    pub measurement: Option<FrameMeasurement>,
    /// The filtered position (the prediction when the frame was lost or an outlier).
    pub filtered: Option<Vector3<f64>>,
    /// The filtered position's covariance, m².
    pub filtered_covariance: Option<Matrix3<f64>>,
    /// What the filter did with the measurement.
    pub filter: Option<FilterOutcome>,
    /// Notes: restarts, gaps, why a look failed.
    pub notes: Vec<String>,
}

/// Follows the drogue through the frames of a sequence, in time order.
#[derive(Debug, Clone)]
pub struct Tracker {
    config: TrackerConfig,
    filter: PositionFilter,
    last_box: Option<BoundingBox>,
    /// Whether the last box was a rim drawn from a washed-out canopy's hub.
    last_washed: bool,
    /// Whether the last box is the tight box of a rim refined in the image.
    last_refined_rim: bool,
    /// Frames left without a recheck for refused contours ([`Recheck::contour_cooldown`]).
    cooldown: usize,
    last_time: Option<f64>,
    last_size: Option<(u32, u32)>,
    lost: usize,
    /// Frames tracked since the detector last looked.
    since_look: usize,
}

impl Tracker {
    /// A tracker with no track yet.
    ///
    /// ```
    /// let t = drogue_pipeline::Tracker::new(Default::default());
    /// assert!(t.filter().position().is_none());
    /// ```
    pub fn new(config: TrackerConfig) -> Self {
        Self {
            config,
            filter: PositionFilter::new(config.filter),
            last_box: None,
            last_washed: false,
            last_refined_rim: false,
            cooldown: 0,
            last_time: None,
            last_size: None,
            lost: 0,
            since_look: 0,
        }
    }

    /// The position filter.
    ///
    /// ```
    /// let t = drogue_pipeline::Tracker::new(Default::default());
    /// assert!(t.filter().velocity().is_none());
    /// ```
    pub fn filter(&self) -> &PositionFilter {
        &self.filter
    }

    /// One more frame without a measurement; after `max_lost` the track restarts.
    fn count_lost(&mut self, notes: &mut Vec<String>) {
        self.lost += 1;
        if self.lost >= self.config.max_lost {
            notes.push(format!(
                "lost for {} frames: the filter restarts at the next detection",
                self.lost
            ));
            self.restart();
        }
    }

    fn restart(&mut self) {
        self.filter.reset();
        self.last_box = None;
        self.last_washed = false;
        self.last_refined_rim = false;
        self.cooldown = 0;
        self.lost = 0;
        self.since_look = 0;
    }

    /// The covariance the filter weighs measurement `m` with: the headline's, widened by
    /// [`FilterConfig::network_rim_floor`] where the rim is the network's.
    fn noise(&self, m: &FrameMeasurement) -> Option<Matrix3<f64>> {
        let c = m.headline.covariance?;
        if m.contours.outer.source == drogue_data::ContourSource::Refined {
            return Some(c);
        }
        let floor = self.config.filter.network_rim_floor * m.headline.position.z.abs();
        Some(c + Matrix3::identity() * floor * floor)
    }

    /// Why a tracked measurement `m` at `t` is doubtful ([`Recheck`]), or `None`.
    fn doubt(
        &self,
        pipeline: &crate::Pipeline,
        t: f64,
        m: &FrameMeasurement,
        recheck: &Recheck,
    ) -> Option<&'static str> {
        if recheck.outlier {
            let d2 = self
                .filter
                .distance_with(t, &m.headline.position, self.noise(m).as_ref());
            if d2.is_some_and(|d2| d2 > self.config.filter.gate) {
                return Some(FAR_FROM_PREDICTION);
            }
        }
        if m.washed_hub.is_some() || self.cooldown > 0 {
            return None;
        }
        let min_semi_minor = pipeline.contours()?.min_semi_minor_px;
        let refusable =
            |contour: &crate::Contour,
             circle: &drogue_geometry::Result<drogue_geometry::CircleMeasurement>| {
                contour.source == drogue_data::ContourSource::Network
                    && circle
                        .as_ref()
                        .is_ok_and(|c| c.fit.ellipse.semi_minor() >= min_semi_minor)
            };
        let d = &m.measurement;
        if recheck.rim_refused && refusable(&m.contours.outer, &d.outer) {
            return Some("its rim contour refused");
        }
        if recheck.hub_refused && refusable(&m.contours.inner, &d.inner) {
            return Some("its hub contour refused");
        }
        None
    }

    /// Whether the fresh measurement `a` should replace the tracked `b` at `t`: it has more
    /// contours refined, or as many and `b` is an outlier of the filter while `a` is not.
    /// Otherwise the tracked one stays: on `flight` seed 25 fresh detections with as many
    /// contours refined but nearer a drifting prediction were 2–6 % off where the tracked
    /// ones were at 0.1–0.3 %.
    fn better(&self, t: f64, a: &FrameMeasurement, b: &FrameMeasurement) -> bool {
        let refined = |m: &FrameMeasurement| {
            [&m.contours.inner, &m.contours.outer]
                .iter()
                .filter(|c| c.source == drogue_data::ContourSource::Refined)
                .count()
        };
        match refined(a).cmp(&refined(b)) {
            std::cmp::Ordering::Greater => true,
            std::cmp::Ordering::Less => false,
            std::cmp::Ordering::Equal => {
                let outlier = |m: &FrameMeasurement| {
                    self.filter
                        .distance_with(t, &m.headline.position, self.noise(m).as_ref())
                        .is_some_and(|d2| d2 > self.config.filter.gate)
                };
                outlier(b) && !outlier(a)
            }
        }
    }

    /// The box where the drogue should be at `t`: the filter's predicted hub centre
    /// projected into the image, with the last box's size scaled by the change of depth.
    fn predicted_box(&self, camera: &Camera, t: f64) -> Option<BoundingBox> {
        let last = self.last_box?;
        let (Some(now), Some(at)) = (self.filter.position(), self.filter.predicted_position(t))
        else {
            return Some(last);
        };
        if at.z <= 0.0 {
            return Some(last);
        }
        let (Some(a), Some(b)) = (camera.project(&now), camera.project(&at)) else {
            return Some(last);
        };
        let scale = (now.z / at.z).clamp(0.5, 2.0);
        let c = last.centre();
        let (w, h) = (last.width * scale, last.height * scale);
        BoundingBox::centred(c + (b - a), w, h).ok()
    }

    /// Record a frame at time `t` that could not be read: the track predicts through it
    /// and counts it as lost.
    ///
    /// ```
    /// let mut t = drogue_pipeline::Tracker::new(Default::default());
    /// let f = t.missing_frame(0.0, "cannot read frame 0".into());
    /// assert_eq!(f.status, drogue_pipeline::TrackStatus::Lost);
    /// ```
    pub fn missing_frame(&mut self, t: f64, why: String) -> TrackFrame {
        let mut notes = vec![why];
        if self.last_time.is_some_and(|t0| t > t0) {
            self.last_time = Some(t);
            self.filter.predict(t);
        }
        self.count_lost(&mut notes);
        TrackFrame {
            status: TrackStatus::Lost,
            bbox: None,
            score: None,
            measurement: None,
            filtered: self.filter.position(),
            filtered_covariance: self.filter.position_covariance(),
            filter: None,
            notes,
        }
    }

    /// Track one frame taken at time `t` (seconds; frames must come in time order).
    ///
    /// ```no_run
    /// # let (finder, frames): (drogue_pipeline::Finder, Vec<(f64, image::GrayImage)>) = todo!();
    /// let mut tracker = drogue_pipeline::Tracker::new(Default::default());
    /// let mut ws = drogue_pipeline::FinderWorkspace::default();
    /// for (t, frame) in &frames {
    ///     let f = tracker.track(&finder, frame, *t, &mut ws);
    ///     println!("{t:.3} s: {} {:?}", f.status.name(), f.filtered);
    /// }
    /// ```
    pub fn track(
        &mut self,
        finder: &Finder,
        frame: &GrayImage,
        t: f64,
        ws: &mut FinderWorkspace,
    ) -> TrackFrame {
        let mut notes = Vec::new();
        let size = (frame.width(), frame.height());
        if let Some(previous) = self.last_size {
            if previous != size {
                notes.push(format!(
                    "frame size changed from {}×{} to {}×{}: the track restarts",
                    previous.0, previous.1, size.0, size.1
                ));
                self.restart();
            }
        }
        if let Some(t0) = self.last_time {
            if !(t > t0) {
                notes.push(format!(
                    "time {t:.3} s does not follow the previous frame's {t0:.3} s: the track restarts"
                ));
                self.restart();
            } else if t - t0 > self.config.max_gap {
                notes.push(format!(
                    "a gap of {:.3} s since the previous frame: the track restarts",
                    t - t0
                ));
                self.restart();
            }
        }
        self.last_size = Some(size);
        self.last_time = Some(t);
        let (pipeline, detector) = (finder.pipeline(), finder.detector());
        let camera = *pipeline.camera();
        let mut status = TrackStatus::Lost;
        let mut result: Option<(BoundingBox, FrameMeasurement)> = None;
        let mut score = None;
        let predicted_box = self.predicted_box(&camera, t);
        let mut from_rim = false;
        // 1. Look where the track says the drogue is.
        if let Some(predicted) = predicted_box {
            // The detector on the region around the predicted box gives a fresh coarse box
            // (a chain of refinements from the last box alone drifts in size); the
            // predicted box is the fallback.
            let every = self.config.look_every;
            let look = every > 0 && self.since_look + 1 >= every;
            let refinement = self.config.track_refinement;
            let washed = refinement.washed_canopy.as_ref();
            // A washed-out canopy's hub is found again at its predicted place directly:
            // the region look and the refiners would box the hub, not the rim drawn from it.
            result = washed
                .filter(|_| self.last_washed)
                .and_then(|w| pipeline.measure_hub_in(frame, &predicted, w, &mut ws.network));
            if result.is_none() {
                from_rim = self.config.from_refined_rim && self.last_refined_rim;
                let (start, refinement) = if from_rim {
                    (
                        predicted,
                        refinement.precise_end(finder.refinement_stages()),
                    )
                } else if look {
                    self.since_look = 0;
                    let start =
                        look_around(detector, frame, &predicted, self.config.region_input, ws)
                            .unwrap_or(predicted);
                    (start, refinement)
                } else {
                    self.since_look += 1;
                    (predicted, refinement)
                };
                match refine_and_measure(finder, frame, &start, refinement, ws) {
                    Ok(found) => result = Some(found),
                    Err(e) => notes.push(format!("not at the predicted place ({e}); re-detecting")),
                }
            }
            if result.is_some() {
                status = TrackStatus::Tracking;
            }
        }
        // 1b. A doubtful tracked measurement is checked by a fresh detection.
        let doubt = match (&result, self.config.recheck) {
            (Some((_, m)), Some(recheck)) => self.doubt(pipeline, t, m, &recheck),
            _ => None,
        };
        self.cooldown = self.cooldown.saturating_sub(1);
        let mut tracked = None;
        // (`result.take()` runs only for a doubtful measurement.)
        if let (Some(why), Some(recheck)) = (doubt, self.config.recheck)
            && let Some(current) = result.take()
        {
            let contour = why != FAR_FROM_PREDICTION;
            let mut best = current;
            let mut improved = false;
            // A tracked frame from the previous rim is looked at again as one without it.
            if contour && from_rim && recheck.contour_look != FreshLook::Frame {
                if let Some(predicted) = predicted_box {
                    let start =
                        look_around(detector, frame, &predicted, self.config.region_input, ws)
                            .unwrap_or(predicted);
                    if let Ok(again) =
                        refine_and_measure(finder, frame, &start, self.config.track_refinement, ws)
                        && self.better(t, &again.1, &best.1)
                    {
                        best = again;
                        improved = true;
                    }
                }
            }
            let whole_frame = !contour
                || (!improved && recheck.contour_look != FreshLook::Region)
                || (!from_rim && recheck.contour_look == FreshLook::Region);
            if whole_frame {
                tracked = Some(best);
            } else {
                notes.push(if improved {
                    format!("the tracked measurement was doubtful ({why}): looked again around it")
                } else {
                    format!(
                        "the tracked measurement was doubtful ({why}); the look around it was no better"
                    )
                });
                if !improved {
                    self.cooldown = recheck.contour_cooldown;
                }
                result = Some(best);
            }
        }
        // 2. Otherwise ask the detector.
        if result.is_none() {
            self.since_look = 0;
            match finder.find(frame, self.config.refinement, ws) {
                Ok(Finding::Found(found)) => {
                    score = Some(found.score);
                    match found.measurement {
                        Ok(m) => {
                            status = if self.last_box.is_some() || self.filter.position().is_some()
                            {
                                TrackStatus::Redetected
                            } else {
                                TrackStatus::Detected
                            };
                            result = Some((found.bbox, m));
                        }
                        Err(e) => notes.push(format!("the detector's box: {e}")),
                    }
                }
                Ok(Finding::NoDrogue(why)) => notes.push(why.to_string()),
                Err(e) => notes.push(format!("detector: {e}")),
            }
        }
        if let (Some(tracked), Some(why)) = (tracked, doubt) {
            let keep_tracked = match &result {
                None => true,
                Some((_, fresh)) => !self.better(t, fresh, &tracked.1),
            };
            if keep_tracked {
                notes.push(format!(
                    "the tracked measurement was doubtful ({why}); the fresh detection was no better"
                ));
                if why != FAR_FROM_PREDICTION {
                    self.cooldown = self.config.recheck.map_or(0, |r| r.contour_cooldown);
                }
                (status, score) = (TrackStatus::Tracking, None);
                result = Some(tracked);
            } else {
                notes.push(format!(
                    "the tracked measurement was doubtful ({why}): re-detected"
                ));
            }
        }
        let (bbox, measurement, outcome) = match result {
            Some((b, m)) => {
                let covariance = self.noise(&m);
                let outcome = self
                    .filter
                    .update_with(t, &m.headline.position, covariance.as_ref());
                // The next frame starts from this frame's own evidence: the refined rim.
                let rim = refined_rim_box(&m);
                self.last_refined_rim = rim.is_some();
                self.last_box = Some(rim.unwrap_or(b));
                self.last_washed = m.washed_hub.is_some();
                self.lost = 0;
                (Some(b), Some(m), Some(outcome))
            }
            None => {
                self.filter.predict(t);
                self.count_lost(&mut notes);
                (None, None, None)
            }
        };
        if let Some(FilterOutcome::Rejected(d2)) = outcome {
            notes.push(format!(
                "measurement rejected as an outlier (squared Mahalanobis distance {d2:.1})"
            ));
        }
        TrackFrame {
            status,
            bbox,
            score,
            measurement,
            filtered: self.filter.position(),
            filtered_covariance: self.filter.position_covariance(),
            filter: outcome,
            notes,
        }
    }
}

/// The tight box of the rim ellipse refined in the image, when the rim was refined (and
/// not drawn from a washed-out canopy's hub).
fn refined_rim_box(m: &FrameMeasurement) -> Option<BoundingBox> {
    if m.washed_hub.is_some() || m.contours.outer.source != drogue_data::ContourSource::Refined {
        return None;
    }
    let fit = drogue_geometry::fit_ellipse(&m.contours.outer.points).ok()?;
    let b = BoundingBox::around_ellipse(&fit.ellipse);
    (b.width.is_finite() && b.height.is_finite() && b.width > 0.0 && b.height > 0.0).then_some(b)
}

/// The detector's best box in a square region around `predicted` (six times its size,
/// at least 384 pixels, inside the frame; downscaled to at most `region_input` pixels a
/// side, or by the detector's own factor if that is more), in frame pixels; `None` when
/// the region is too small or the best cell's box is not near the predicted one.
/// `start` refined by `refinement` and measured, a washed-out canopy found by
/// `refinement`'s settings for it.
fn refine_and_measure(
    finder: &Finder,
    frame: &GrayImage,
    start: &BoundingBox,
    refinement: Refinement,
    ws: &mut FinderWorkspace,
) -> crate::Result<(BoundingBox, FrameMeasurement)> {
    let refined = finder.refine_box(frame, start, refinement, ws);
    let washed = refinement.washed_canopy.as_ref();
    finder
        .pipeline()
        .measure_refined(frame, &refined, washed, &mut ws.network)
}

fn look_around(
    detector: &Detector,
    frame: &GrayImage,
    predicted: &BoundingBox,
    region_input: f64,
    ws: &mut FinderWorkspace,
) -> Option<BoundingBox> {
    let c = predicted.centre();
    let region = SquareRegion::around(
        frame,
        c,
        (6.0 * predicted.width.max(predicted.height)).max(384.0),
    );
    let SquareRegion { x0, y0, side } = region;
    // A large region is looked at more coarsely: its drogue is large too, and the cost
    // stays that of a smaller region.
    let factor = detector
        .config()
        .downscale
        .max((side / region_input.max(1.0)).ceil() as u32);
    // The detector's edge padding is for drogues nearer the input's edge than its first
    // cell's centre; a drogue further in needs none (the cells over it see no padding, so
    // its box is the same), and padding would only add cost: a 96-pixel input padded is
    // 160 pixels, 2.8 times the work.
    let reach = drogue_detect::CELL_ORIGIN * f64::from(factor);
    let near_edge = (c.x - x0)
        .min(x0 + side - c.x)
        .min(c.y - y0)
        .min(y0 + side - c.y)
        < reach;
    let input = detector.input_region(frame, region.pixels(), factor, near_edge);
    let found = detector.detect_input(&input, &mut ws.detector).ok()??;
    let b = region.in_frame(&found.bbox);
    (b.iou(predicted) >= 0.3).then_some(b)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    /// A filter for slow motion, so that the tests check the logic, not the defaults.
    const SMOOTH: FilterConfig = FilterConfig {
        lateral_acceleration: 1.0,
        depth_acceleration: 1.0,
        lateral_noise: 0.004,
        depth_noise: 0.02,
        initial_speed: 2.0,
        gate: 16.27,
        restart_after_outliers: 3,
        max_speed: 30.0,
        measured_covariance: true,
        covariance_floor: 0.002,
        network_rim_floor: 0.01,
        max_agility: 100.0,
    };

    /// A drogue approaching at 2 m/s with a lateral swing, measured with noise of the
    /// configured size: the filtered track is closer to the truth than the measurements.
    #[test]
    fn the_filter_beats_its_measurements_and_rejects_outliers() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let config = SMOOTH;
        let mut filter = PositionFilter::new(config);
        let (mut raw_error, mut filtered_error, mut rejected) = (0.0, 0.0, 0);
        let n = 300;
        for i in 0..n {
            let t = i as f64 / 30.0;
            let truth = Vector3::new(0.3 * (1.3 * t).sin(), 0.2 * (0.7 * t).cos(), 25.0 - 2.0 * t);
            let mut noise = || {
                let u: f64 = rng.random_range(-1.0..1.0);
                u * 3f64.sqrt()
            };
            let z = truth.z;
            let mut measured = truth
                + Vector3::new(
                    noise() * config.lateral_noise * z,
                    noise() * config.lateral_noise * z,
                    noise() * config.depth_noise * z,
                );
            if i % 50 == 25 {
                measured.x += 2.0; // a gross outlier
            }
            match filter.update(t, &measured) {
                FilterOutcome::Rejected(_) => rejected += 1,
                FilterOutcome::Restarted => panic!("restarted at frame {i}"),
                _ => {}
            }
            if i >= 30 && i % 50 != 25 {
                raw_error += (measured - truth).norm() / z;
                let f = filter.position().unwrap_or_else(|| panic!("no state"));
                filtered_error += (f - truth).norm() / z;
            }
        }
        assert_eq!(rejected, 6);
        assert!(
            filtered_error < 0.6 * raw_error,
            "filtered {filtered_error} vs raw {raw_error}"
        );
    }

    #[test]
    fn repeated_outliers_restart_the_filter_at_the_new_place() {
        let mut filter = PositionFilter::new(SMOOTH);
        for i in 0..10 {
            filter.update(i as f64 * 0.1, &Vector3::new(0.0, 0.0, 10.0));
        }
        let jumped = Vector3::new(3.0, 0.0, 10.0);
        assert!(matches!(
            filter.update(1.0, &jumped),
            FilterOutcome::Rejected(_)
        ));
        assert!(matches!(
            filter.update(1.1, &jumped),
            FilterOutcome::Rejected(_)
        ));
        assert_eq!(filter.update(1.2, &jumped), FilterOutcome::Restarted);
        let p = filter.position().unwrap_or_else(|| panic!("no state"));
        assert!((p - jumped).norm() < 1e-9, "{p:?}");
        let v = filter.velocity().unwrap_or_else(|| panic!("no state"));
        assert!(v.norm() < 1e-9, "{v:?}");
    }

    /// Outliers that scatter (a look that slid onto a wing edge, then onto the hose) are
    /// bad measurements, not a new place: the filter keeps its track, and a run that
    /// agrees after them still restarts it.
    #[test]
    fn scattered_outliers_do_not_restart_the_filter() {
        let mut filter = PositionFilter::new(SMOOTH);
        for i in 0..10 {
            filter.update(i as f64 * 0.1, &Vector3::new(0.0, 0.0, 10.0));
        }
        let before = filter.position().unwrap_or_else(|| panic!("no state"));
        for (k, wrong) in [
            Vector3::new(3.0, 0.0, 10.0),
            Vector3::new(-3.0, 0.0, 10.0),
            Vector3::new(0.0, 0.0, 6.0),
            Vector3::new(0.0, 3.0, 10.0),
        ]
        .iter()
        .enumerate()
        {
            let t = 1.0 + k as f64 * 0.1;
            assert!(filter.distance(t, wrong).is_some_and(|d| d > SMOOTH.gate));
            assert!(
                matches!(filter.update(t, wrong), FilterOutcome::Rejected(_)),
                "outlier {k}"
            );
        }
        let after = filter.position().unwrap_or_else(|| panic!("no state"));
        assert!((after - before).norm() < 0.05, "{before:?} → {after:?}");
        let moved = Vector3::new(0.0, 3.0, 10.0);
        assert!(matches!(
            filter.update(1.4, &moved),
            FilterOutcome::Rejected(_)
        ));
        assert_eq!(filter.update(1.5, &moved), FilterOutcome::Restarted);
    }

    /// Frames at a third of the rate they are timed at (a folder of every third frame
    /// read at 30 frames/s): the drogue seems to close three times as fast as the filter
    /// expects, and every measurement is an outlier of the old track. The run of outliers
    /// lies on one path, and the filter restarts on it, velocity included, within the
    /// three frames that make a run, and then follows.
    #[test]
    fn a_consistent_run_of_outliers_restarts_the_filter_on_their_path() {
        let mut filter = PositionFilter::new(FilterConfig::default());
        let truth = |t: f64| Vector3::new(0.2, -0.1, 25.0 - 24.0 * t);
        let mut restarts = 0;
        for k in 0..30 {
            let t = k as f64 / 30.0;
            // A steady approach first (the frames at their real rate), then the fast one.
            let z = if k < 6 {
                Vector3::new(0.2, -0.1, 25.0)
            } else {
                truth(t - 6.0 / 30.0)
            };
            // The joint fit's covariance: 0.3 % of the depth.
            let tight = Matrix3::identity() * (0.003 * z.z).powi(2);
            if filter.update_with(t, &z, Some(&tight)) == FilterOutcome::Restarted {
                restarts += 1;
            }
            if k >= 10 {
                let f = filter.position().unwrap_or_else(|| panic!("no state"));
                assert!(
                    (f - z).norm() / z.z < 0.01,
                    "frame {k}: filtered {f:?}, measured {z:?}"
                );
            }
        }
        assert_eq!(restarts, 1);
        let v = filter.velocity().unwrap_or_else(|| panic!("no state"));
        assert!((v.z + 24.0).abs() < 1.0, "{v:?}");
    }

    /// A look that slid from a 30 m drogue onto a wing edge and along it (seed 14: Z 19.7,
    /// 13.8, 9.3 m in three frames) lies roughly on a line, but one at 150 m/s: no restart.
    #[test]
    fn a_run_of_outliers_faster_than_the_drogue_can_move_does_not_restart() {
        let mut filter = PositionFilter::new(FilterConfig::default());
        for k in 0..30 {
            filter.update(k as f64 / 30.0, &Vector3::new(0.5, 0.2, 30.0));
        }
        for (k, depth) in [19.7, 13.8, 9.3, 5.0].into_iter().enumerate() {
            let outcome = filter.update((30 + k) as f64 / 30.0, &Vector3::new(0.4, 0.2, depth));
            assert!(
                matches!(outcome, FilterOutcome::Rejected(_)),
                "{k}: {outcome:?}"
            );
        }
        let p = filter.position().unwrap_or_else(|| panic!("no state"));
        assert!((p.z - 30.0).abs() < 0.5, "{p:?}");
    }

    /// A braking far harder than the motion model's accelerations allow (30 m/s² along
    /// the line of sight for a second: a closing receiver's braking in frames timed at a
    /// third of their real rate is nine times harder), measured to 5 cm: with its process
    /// noise raised while the innovations keep one sign, the filter lags it less than
    /// with fixed noise, and calms down again once the motion is steady.
    #[test]
    fn the_process_noise_rises_while_the_filter_lags() {
        let run = |max_agility: f64| {
            let mut filter = PositionFilter::new(FilterConfig {
                max_agility,
                ..FilterConfig::default()
            });
            let tight = Matrix3::identity() * 2.5e-3;
            let mut lag = 0.0;
            for k in 0..90 {
                let t = k as f64 / 30.0;
                // 20 m/s braking to rest in the first 2/3 s, then at rest.
                let braking = t.min(2.0 / 3.0);
                let z = Vector3::new(0.3, 0.0, 30.0 - 20.0 * braking + 15.0 * braking * braking);
                filter.update_with(t, &z, Some(&tight));
                if (5..45).contains(&k) {
                    let f = filter.position().unwrap_or_else(|| panic!("no state"));
                    lag += (f - z).norm();
                }
            }
            (lag / 40.0, filter.agility)
        };
        let (fixed, _) = run(1.0);
        let (agile, calm) = run(100.0);
        assert!(agile < 0.9 * fixed, "agile {agile} m, fixed {fixed} m");
        assert!(calm < 2.0, "agility {calm} a second after the braking");
    }

    #[test]
    fn prediction_follows_the_velocity() {
        let mut filter = PositionFilter::new(SMOOTH);
        for i in 0..30 {
            let t = i as f64 * 0.1;
            filter.update(t, &Vector3::new(0.0, 0.0, 20.0 - 2.0 * t));
        }
        let v = filter.velocity().unwrap_or_else(|| panic!("no state"));
        assert!((v.z + 2.0).abs() < 0.05, "{v:?}");
        let ahead = filter
            .predicted_position(3.9)
            .unwrap_or_else(|| panic!("no state"));
        assert!((ahead.z - (20.0 - 2.0 * 3.9)).abs() < 0.05, "{ahead:?}");
    }
}
