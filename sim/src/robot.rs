//! A differential-drive robot with a box footprint and a mounted camera,
//! physically blocked by what is not traversable.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use parry3d_f64::shape::Cuboid;
use serde::{Deserialize, Serialize};

use crate::{SimError, World};
use plantnav::camera::optical_pose;

/// Robot settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotSpec {
    /// Footprint `[length, width]`, metres.
    pub footprint: [f64; 2],
    /// Body height, metres (the contact box spans 0.05 m up to this).
    pub body_height: f64,
    /// Top speed, m/s.
    pub max_speed: f64,
    /// Top turn rate, rad/s.
    pub max_turn_rate: f64,
    /// Camera position in the base frame `[forward, left, up]`, metres.
    pub camera_position: [f64; 3],
    /// Camera tilt down, degrees.
    pub camera_pitch_deg: f64,
}

impl Default for RobotSpec {
    fn default() -> Self {
        Self {
            footprint: [0.5, 0.4],
            body_height: 0.5,
            max_speed: 0.4,
            max_turn_rate: 1.0,
            camera_position: [0.25, 0.0, 0.6],
            camera_pitch_deg: 20.0,
        }
    }
}

impl RobotSpec {
    /// Checks sizes, speeds and the camera mount; the error names the key
    /// (`robot.body.…`, as the scenario file nests it) and its range.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |f: &str, m: String| Err(SimError::Invalid { field: format!("robot.body.{f}"), message: m });
        // Upper bounds catch unit mistakes (millimetres for metres) and keep
        // the simulated contact checks small.
        for (f, v, max) in [
            ("footprint[0]", self.footprint[0], 10.0),
            ("footprint[1]", self.footprint[1], 10.0),
            ("body_height", self.body_height, 5.0),
            ("max_speed", self.max_speed, 5.0),
            ("max_turn_rate", self.max_turn_rate, 10.0),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= max) {
                return bad(f, format!("{v} must be in (0, {max}]"));
            }
        }
        // The contact box starts 5 cm up.
        if self.body_height <= 0.05 {
            return bad("body_height", format!("{} m must be above the 0.05 m ground clearance", self.body_height));
        }
        let c = self.camera_position;
        if !c.iter().all(|v| v.is_finite() && v.abs() <= 5.0) {
            return bad("camera_position", format!("{c:?} must be finite, within 5 m of the base"));
        }
        let p = self.camera_pitch_deg;
        if !(p.is_finite() && (-90.0..=90.0).contains(&p)) {
            return bad("camera_pitch_deg", format!("{p} must be in [-90, 90] degrees"));
        }
        Ok(())
    }

    /// Radius of the largest circle inside the footprint.
    pub fn inscribed_radius(&self) -> f64 {
        self.footprint[0].min(self.footprint[1]) / 2.0
    }

    /// Radius of the smallest circle around the footprint.
    pub fn circumscribed_radius(&self) -> f64 {
        self.footprint[0].hypot(self.footprint[1]) / 2.0
    }
}

/// The robot's state: a planar pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Robot {
    /// Settings.
    pub spec: RobotSpec,
    /// Position x, metres.
    pub x: f64,
    /// Position y, metres.
    pub y: f64,
    /// Heading, radians.
    pub yaw: f64,
}

impl Robot {
    /// The angle from the robot's heading to `target` `(x, y)`, in (−π, π].
    pub fn heading_error(&self, target: (f64, f64)) -> f64 {
        let heading = (target.1 - self.y).atan2(target.0 - self.x);
        (heading - self.yaw + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
    }

    /// A robot at `[x, y, yaw_deg]`.
    pub fn new(spec: RobotSpec, start: [f64; 3]) -> Self {
        Self { spec, x: start[0], y: start[1], yaw: start[2].to_radians() }
    }

    /// Base pose in 3D.
    pub fn t_map_base(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(self.x, self.y, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.yaw),
        )
    }

    /// Camera pose (optical frame), map frame.
    pub fn t_map_camera(&self) -> Isometry3<f64> {
        let c = self.t_map_base() * Point3::from(self.spec.camera_position);
        optical_pose(c, self.yaw, self.spec.camera_pitch_deg.to_radians())
    }

    fn body(&self) -> (Cuboid, Isometry3<f64>) {
        let h = self.spec.body_height;
        let half = Vector3::new(self.spec.footprint[0] / 2.0, self.spec.footprint[1] / 2.0, (h - 0.05) / 2.0);
        (Cuboid::new(half), self.t_map_base() * Isometry3::translation(0.0, 0.0, 0.05 + half.z))
    }

    /// Whether the body touches something it cannot push through.
    pub fn in_collision(&self, world: &World) -> bool {
        let (shape, pose) = self.body();
        world.blocks(&shape, &pose)
    }

    /// Drives at `v` m/s and `omega` rad/s (clamped) for `dt` seconds, in
    /// small steps; stops where the body would hit something. Returns the
    /// distance actually travelled.
    pub fn drive(&mut self, world: &World, v: f64, omega: f64, dt: f64) -> f64 {
        let mut travelled = 0.0;
        for _ in 0..DRIVE_STEPS {
            let next = self.step(v, omega, dt);
            if next.in_collision(world) {
                break;
            }
            travelled += (v.clamp(-self.spec.max_speed, self.spec.max_speed) * dt / f64::from(DRIVE_STEPS)).abs();
            *self = next;
        }
        travelled
    }

    /// Where the body meets what it cannot push through if it drives one
    /// more of [`drive`](Self::drive)'s small steps at `v`, `omega`: the
    /// points on those obstacles' surfaces nearest it, with the index of
    /// the primitive each lies on (empty when the step is free). What a
    /// bumper or a stalled drive would report.
    pub fn contacts(&self, world: &World, v: f64, omega: f64, dt: f64) -> Vec<(usize, Point3<f64>)> {
        let next = self.step(v, omega, dt);
        if !next.in_collision(world) {
            return Vec::new();
        }
        let (shape, pose) = next.body();
        world.contact_points(&shape, &pose)
    }

    /// The pose one small step of `dt / DRIVE_STEPS` on (`v`, `omega` clamped).
    fn step(&self, v: f64, omega: f64, dt: f64) -> Robot {
        let v = v.clamp(-self.spec.max_speed, self.spec.max_speed);
        let omega = omega.clamp(-self.spec.max_turn_rate, self.spec.max_turn_rate);
        let h = dt / f64::from(DRIVE_STEPS);
        let mut next = *self;
        next.yaw += omega * h;
        next.x += v * h * next.yaw.cos();
        next.y += v * h * next.yaw.sin();
        next
    }
}

/// Small steps per [`Robot::drive`] call, each checked for collision.
const DRIVE_STEPS: u32 = 5;

/// Turn rate per radian of heading error, 1/s.
pub const TURN_GAIN: f64 = 2.0;

/// Pure pursuit on a waypoint list: the command `(v, omega)` towards the
/// first waypoint at least `lookahead` away.
pub fn follow(robot: &Robot, path: &[(f64, f64)], lookahead: f64) -> (f64, f64) {
    let Some(&target) = path.iter().find(|p| (p.0 - robot.x).hypot(p.1 - robot.y) >= lookahead).or(path.last()) else {
        return (0.0, 0.0);
    };
    let err = robot.heading_error(target);
    let omega = TURN_GAIN * err;
    // Turn in place when facing away; slow down in turns.
    let v = if err.abs() > 0.8 { 0.0 } else { robot.spec.max_speed * err.cos().max(0.0) };
    (v, omega)
}
