//! Stuck detection by progress, in the shape of nav2's
//! `SimpleProgressChecker`: the robot makes progress when it moves farther
//! than [`ProgressConfig::required_movement_radius`] from a baseline pose;
//! when it has not done so for [`ProgressConfig::movement_time_allowance`]
//! seconds it is stuck. Moving out of the radius sets a new baseline.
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
}

impl Default for ProgressConfig {
    fn default() -> Self {
        Self { required_movement_radius: 0.1, movement_time_allowance: 4.0 }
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
    #[error("progress check at a non-finite pose ({x}, {y}) or time {time}")]
    NotFinite {
        /// x, metres.
        x: f64,
        /// y, metres.
        y: f64,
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
    baseline: Option<(Point2<f64>, f64)>,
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
    /// baseline (which then moves to `position`), or the allowance since the
    /// baseline has not run out. The first call after [`reset`](Self::reset)
    /// sets the baseline and returns `true`.
    pub fn check(&mut self, position: Point2<f64>, time: f64) -> Result<bool, ProgressError> {
        if !(position.x.is_finite() && position.y.is_finite() && time.is_finite()) {
            return Err(ProgressError::NotFinite { x: position.x, y: position.y, time });
        }
        match self.baseline {
            Some((at, since)) if (position - at).norm() <= self.config.required_movement_radius => {
                Ok(time - since <= self.config.movement_time_allowance)
            }
            _ => {
                self.baseline = Some((position, time));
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
        ProgressChecker::new(ProgressConfig { required_movement_radius: 0.5, movement_time_allowance: 10.0 }).unwrap()
    }

    #[test]
    fn standing_still_past_the_allowance_is_no_progress() {
        let mut c = checker();
        let p = Point2::new(1.0, 2.0);
        assert!(c.check(p, 0.0).unwrap());
        assert!(c.check(p, 10.0).unwrap(), "exactly the allowance is still progress");
        assert!(!c.check(p, 10.1).unwrap());
        assert!(!c.check(Point2::new(1.4, 2.0), 11.0).unwrap(), "inside the radius does not count");
    }

    #[test]
    fn leaving_the_radius_moves_the_baseline() {
        let mut c = checker();
        assert!(c.check(Point2::new(0.0, 0.0), 0.0).unwrap());
        assert!(c.check(Point2::new(0.6, 0.0), 9.0).unwrap());
        // The allowance now counts from t = 9 at x = 0.6.
        assert!(c.check(Point2::new(0.7, 0.0), 18.0).unwrap());
        assert!(!c.check(Point2::new(0.7, 0.0), 19.5).unwrap());
    }

    #[test]
    fn reset_forgets_the_baseline() {
        let mut c = checker();
        c.check(Point2::new(0.0, 0.0), 0.0).unwrap();
        assert!(!c.check(Point2::new(0.0, 0.0), 20.0).unwrap());
        c.reset();
        assert!(c.check(Point2::new(0.0, 0.0), 20.0).unwrap());
        assert!(!c.check(Point2::new(0.0, 0.0), 30.5).unwrap());
    }

    #[test]
    fn bad_settings_and_inputs_are_errors() {
        for (r, t) in [(0.0, 1.0), (-1.0, 1.0), (f64::NAN, 1.0), (0.1, 0.0), (0.1, f64::INFINITY)] {
            let e = ProgressChecker::new(ProgressConfig { required_movement_radius: r, movement_time_allowance: t });
            assert!(e.is_err(), "{r} {t}");
        }
        let e = ProgressChecker::new(ProgressConfig { required_movement_radius: -1.0, ..Default::default() });
        assert!(e.unwrap_err().to_string().contains("required_movement_radius"));
        let mut c = checker();
        assert!(c.check(Point2::new(f64::NAN, 0.0), 0.0).is_err());
        assert!(c.check(Point2::new(0.0, 0.0), f64::NAN).is_err());
    }
}
