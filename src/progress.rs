//! Stuck detection by progress, in the shape of nav2's
//! `PoseProgressChecker`: the robot makes progress when it moves farther
//! than [`ProgressConfig::required_movement_radius`] from a baseline pose
//! or turns by more than [`ProgressConfig::required_movement_angle`]; when
//! it has done neither for [`ProgressConfig::movement_time_allowance`]
//! seconds it is stuck. Progress sets a new baseline. The angle lets a
//! robot whose turn on the spot is blocked (its corner against a leg)
//! count as stuck while a free turn on the spot does not.
//!
//! The checker knows no path and no goal: the caller calls
//! [`ProgressChecker::check`] while it commands motion and
//! [`ProgressChecker::reset`] when it stops commanding (waiting at a
//! blockage is not "no progress") or when the situation changes (a new
//! goal, a refinement that opened the way).

use nalgebra::Point2;
use serde::{Deserialize, Serialize};

/// Progress checking settings (nav2's names).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProgressConfig {
    /// The robot must leave a circle of this radius around its baseline
    /// position to make progress, metres.
    pub required_movement_radius: f64,
    /// Seconds without progress that make the robot stuck.
    pub movement_time_allowance: f64,
    /// Turning by more than this from the baseline heading is progress
    /// too, radians (nav2's default).
    pub required_movement_angle: f64,
}

impl Default for ProgressConfig {
    fn default() -> Self {
        Self { required_movement_radius: 0.1, movement_time_allowance: 4.0, required_movement_angle: 0.5 }
    }
}

/// A progress setting out of range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProgressError {
    /// A setting is not finite and positive; names the field.
    #[error("progress.{field} = {value} must be finite and > 0")]
    Config {
        /// The setting.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// A pose or time given to [`ProgressChecker::check`] is not finite.
    #[error("progress check at a non-finite pose ({x}, {y}) heading {yaw} or time {time}")]
    NotFinite {
        /// x, metres.
        x: f64,
        /// y, metres.
        y: f64,
        /// Heading, radians.
        yaw: f64,
        /// Time, seconds.
        time: f64,
    },
}

impl ProgressConfig {
    /// Checks that both settings are finite and positive.
    pub fn validate(&self) -> Result<(), ProgressError> {
        for (field, value) in [
            ("required_movement_radius", self.required_movement_radius),
            ("movement_time_allowance", self.movement_time_allowance),
            ("required_movement_angle", self.required_movement_angle),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(ProgressError::Config { field, value });
            }
        }
        Ok(())
    }
}

/// Whether the robot still makes progress.
#[derive(Debug, Clone)]
pub struct ProgressChecker {
    config: ProgressConfig,
    /// Position, heading and time of the baseline.
    baseline: Option<(Point2<f64>, f64, f64)>,
}

impl ProgressChecker {
    /// A checker with no baseline yet.
    pub fn new(config: ProgressConfig) -> Result<Self, ProgressError> {
        config.validate()?;
        Ok(Self { config, baseline: None })
    }

    /// The settings.
    pub fn config(&self) -> &ProgressConfig {
        &self.config
    }

    /// `true` while the robot makes progress: it left the radius around the
    /// baseline or turned past the angle from its heading (the baseline
    /// then moves to `position`, `yaw`), or the allowance since the
    /// baseline has not run out. The first call after [`reset`](Self::reset)
    /// sets the baseline and returns `true`.
    pub fn check(&mut self, position: Point2<f64>, yaw: f64, time: f64) -> Result<bool, ProgressError> {
        if !(position.x.is_finite() && position.y.is_finite() && yaw.is_finite() && time.is_finite()) {
            return Err(ProgressError::NotFinite { x: position.x, y: position.y, yaw, time });
        }
        let turned = |from: f64| (yaw - from).sin().atan2((yaw - from).cos()).abs();
        match self.baseline {
            Some((at, heading, since))
                if (position - at).norm() <= self.config.required_movement_radius
                    && turned(heading) <= self.config.required_movement_angle =>
            {
                Ok(time - since <= self.config.movement_time_allowance)
            }
            _ => {
                self.baseline = Some((position, yaw, time));
                Ok(true)
            }
        }
    }

    /// Forgets the baseline: the next [`check`](Self::check) starts afresh.
    pub fn reset(&mut self) {
        self.baseline = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn checker() -> ProgressChecker {
        ProgressChecker::new(ProgressConfig {
            required_movement_radius: 0.5,
            movement_time_allowance: 10.0,
            required_movement_angle: 0.5,
        })
        .unwrap()
    }

    #[test]
    fn standing_still_past_the_allowance_is_no_progress() {
        let mut c = checker();
        let p = Point2::new(1.0, 2.0);
        assert!(c.check(p, 0.0, 0.0).unwrap());
        assert!(c.check(p, 0.0, 10.0).unwrap(), "exactly the allowance is still progress");
        assert!(!c.check(p, 0.0, 10.1).unwrap());
        assert!(!c.check(Point2::new(1.4, 2.0), 0.0, 11.0).unwrap(), "inside the radius does not count");
    }

    #[test]
    fn leaving_the_radius_moves_the_baseline() {
        let mut c = checker();
        assert!(c.check(Point2::new(0.0, 0.0), 0.0, 0.0).unwrap());
        assert!(c.check(Point2::new(0.6, 0.0), 0.0, 9.0).unwrap());
        // The allowance now counts from t = 9 at x = 0.6.
        assert!(c.check(Point2::new(0.7, 0.0), 0.0, 18.0).unwrap());
        assert!(!c.check(Point2::new(0.7, 0.0), 0.0, 19.5).unwrap());
    }

    #[test]
    fn turning_counts_and_a_blocked_turn_does_not() {
        let mut c = checker();
        let p = Point2::new(0.0, 0.0);
        assert!(c.check(p, 3.0, 0.0).unwrap());
        assert!(c.check(p, -3.0, 9.0).unwrap(), "0.28 rad across the wrap: within the allowance");
        assert!(!c.check(p, -2.9, 10.1).unwrap(), "0.38 rad from the heading at 0 s is not a turn");
        c.reset();
        assert!(c.check(p, 0.0, 20.0).unwrap());
        assert!(c.check(p, 0.6, 29.0).unwrap(), "a turn past the angle moves the baseline");
        assert!(c.check(p, 0.7, 38.0).unwrap());
        assert!(!c.check(p, 0.7, 39.5).unwrap());
        let e = ProgressChecker::new(ProgressConfig { required_movement_angle: 0.0, ..Default::default() });
        assert!(e.unwrap_err().to_string().contains("required_movement_angle"));
        let e = c.check(p, f64::INFINITY, 40.0).unwrap_err();
        assert!(e.to_string().contains("heading inf"), "{e}");
    }

    #[test]
    fn reset_forgets_the_baseline() {
        let mut c = checker();
        c.check(Point2::new(0.0, 0.0), 0.0, 0.0).unwrap();
        assert!(!c.check(Point2::new(0.0, 0.0), 0.0, 20.0).unwrap());
        c.reset();
        assert!(c.check(Point2::new(0.0, 0.0), 0.0, 20.0).unwrap());
        assert!(!c.check(Point2::new(0.0, 0.0), 0.0, 30.5).unwrap());
    }

    #[test]
    fn bad_settings_and_inputs_are_errors() {
        for (r, t) in [(0.0, 1.0), (-1.0, 1.0), (f64::NAN, 1.0), (0.1, 0.0), (0.1, f64::INFINITY)] {
            let e = ProgressChecker::new(ProgressConfig {
                required_movement_radius: r,
                movement_time_allowance: t,
                ..Default::default()
            });
            assert!(e.is_err(), "{r} {t}");
        }
        let e = ProgressChecker::new(ProgressConfig { required_movement_radius: -1.0, ..Default::default() });
        assert!(e.unwrap_err().to_string().contains("required_movement_radius"));
        let mut c = checker();
        assert!(c.check(Point2::new(f64::NAN, 0.0), 0.0, 0.0).is_err());
        assert!(c.check(Point2::new(0.0, 0.0), 0.0, f64::NAN).is_err());
    }
}
