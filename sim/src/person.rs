//! A person who walks to plant parts and touches them with the right hand,
//! and what a pose detector would report of it: the hand's pixel, with
//! noise and a confidence, or nothing when it is hidden or out of view.

use nalgebra::{Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::world::{ARM_RADIUS_M, person_shapes, rest_hand, right_shoulder};
use crate::{CameraRig, Primitive, SimError, World};

/// The person's behaviour in a scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PersonSpec {
    /// Where they stand at the start `[x, y]`, metres.
    pub start: [f64; 2],
    /// Waypoints `[x, y]` walked through in order before any touch; after
    /// them the last waypoint is where the person returns to and stays.
    #[serde(default)]
    pub walk: Vec<[f64; 2]>,
    /// The parts they touch, in order `[x, y, z]`, metres.
    #[serde(default)]
    pub touch: Vec<[f64; 3]>,
    /// Walking speed, m/s.
    #[serde(default = "default_speed")]
    pub speed: f64,
    /// Seconds the hand stays on each touched part.
    #[serde(default = "default_dwell")]
    pub dwell: f64,
    /// Only start walking once the robot reports it is stuck.
    #[serde(default = "yes")]
    pub wait_for_stuck: bool,
    /// After the listed parts, touch up to this many plant parts that the
    /// robot names as blocking its way (one at a time, while it is stuck).
    #[serde(default)]
    pub touch_named: usize,
    /// Pixel noise σ of the detected hand keypoint.
    #[serde(default = "default_pixel_noise")]
    pub keypoint_noise_px: f64,
}

fn default_speed() -> f64 {
    0.8
}
fn default_dwell() -> f64 {
    1.5
}
fn yes() -> bool {
    true
}
fn default_pixel_noise() -> f64 {
    2.0
}

pub use plantnav::touch::HandKeypoint;

/// The person's state.
#[derive(Debug, Clone)]
pub struct Person {
    spec: PersonSpec,
    position: Point3<f64>,
    home: [f64; 2],
    next_walk: usize,
    next_touch: usize,
    dwell_left: f64,
    active: bool,
    named_left: usize,
    /// Whether the last queued touch is one the robot named.
    named_pending: bool,
    /// A disc (centre, radius) the person does not step into: a moving robot.
    keep_clear: Option<([f64; 2], f64)>,
}

/// The longest a person rests a hand on one part, seconds.
pub const MAX_DWELL_S: f64 = 600.0;

/// The most waypoints and touches a person's list may hold.
const MAX_POINTS: usize = 1000;

/// How much of the arm next to the hand does not hide it, metres: a pose
/// detector places the hand at the end of a forearm it sees (the hand is
/// found by the arm that leads to it, as OpenPose-style detectors do).
pub const FOREARM_M: f64 = 0.3;

impl PersonSpec {
    /// Checks speeds, durations and that every point is finite and inside
    /// the world's extent; the error names the key (`person.…`).
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |f: &str, m: String| Err(SimError::Invalid { field: format!("person.{f}"), message: m });
        if !(self.speed.is_finite() && self.speed > 0.0 && self.speed <= 10.0) {
            return bad("speed", format!("{} must be in (0, 10] m/s", self.speed));
        }
        if !(self.dwell.is_finite() && (0.0..=MAX_DWELL_S).contains(&self.dwell)) {
            return bad("dwell", format!("{} must be in [0, {MAX_DWELL_S}] s", self.dwell));
        }
        if !(self.keypoint_noise_px.is_finite() && (0.0..=100.0).contains(&self.keypoint_noise_px)) {
            return bad("keypoint_noise_px", format!("{} must be in [0, 100] px", self.keypoint_noise_px));
        }
        if self.walk.len() > MAX_POINTS || self.touch.len() > MAX_POINTS || self.touch_named > MAX_POINTS {
            return bad("walk/touch/touch_named", format!("at most {MAX_POINTS} each"));
        }
        // A person at 1e308 m reached parry3d's BVH and panicked there.
        let max = crate::world::MAX_EXTENT_M;
        let inside = |p: &[f64]| p.iter().all(|v| v.is_finite() && v.abs() <= max);
        let points = [("start", &self.start[..])]
            .into_iter()
            .chain(self.walk.iter().map(|p| ("walk", &p[..])))
            .chain(self.touch.iter().map(|p| ("touch", &p[..])));
        for (f, p) in points {
            if !inside(p) {
                return bad(f, format!("{p:?} must be finite and within {max} m of the origin"));
            }
        }
        Ok(())
    }
}

impl Person {
    /// A person at the start of a scenario.
    pub fn new(spec: PersonSpec) -> Result<Self, SimError> {
        spec.validate()?;
        let active = !spec.wait_for_stuck;
        let spec_named = spec.touch_named;
        Ok(Self {
            position: Point3::new(spec.start[0], spec.start[1], 0.0),
            home: spec.walk.last().copied().unwrap_or(spec.start),
            next_walk: 0,
            spec,
            next_touch: 0,
            dwell_left: 0.0,
            active,
            named_left: spec_named,
            named_pending: false,
            keep_clear: None,
        })
    }

    /// Starts the walk (when the robot asks for help).
    pub fn call(&mut self) {
        self.active = true;
    }

    /// Whether the person would now touch a part the robot names: every
    /// queued touch is done and named touches are left.
    pub fn wants_named_part(&self) -> bool {
        self.done() && self.named_left > 0
    }

    /// Queues a touch of a part the robot named (and calls the person).
    pub fn touch_named_part(&mut self, part: Point3<f64>) {
        if self.named_left > 0 {
            self.named_left -= 1;
            self.named_pending = true;
            self.spec.touch.push([part.x, part.y, part.z]);
            self.active = true;
        }
    }

    /// Drops a named touch not yet begun, as a person told "never mind"
    /// would (the robot found its way without it): they stay where they
    /// stand. `true` when one was dropped.
    pub fn withdraw_named_part(&mut self) -> bool {
        let queued = self.named_pending && self.dwell_left == 0.0 && self.next_touch + 1 == self.spec.touch.len();
        if queued {
            self.spec.touch.pop();
            self.named_left += 1;
            self.named_pending = false;
            self.home = [self.position.x, self.position.y];
        }
        queued
    }

    /// Keeps the person out of a disc (the robot: with room to spare while
    /// it moves, their body's half width while it stands) on their next
    /// steps; `None` lets them walk anywhere. People do not walk into a
    /// machine that is moving, nor up to it from behind, nor through one.
    pub fn keep_clear_of(&mut self, disc: Option<([f64; 2], f64)>) {
        self.keep_clear = disc;
    }

    /// Makes `to` the place the person goes back to and stays, and sends
    /// them there once their touches are done: a helper the robot names as
    /// what blocks it steps out of its way.
    pub fn step_aside(&mut self, to: [f64; 2]) {
        self.home = to;
        self.active = true;
    }

    /// Whether the person is back home (the start, or the walk's last
    /// waypoint), after the touches.
    pub fn at_home(&self) -> bool {
        (self.position.x - self.home[0]).hypot(self.position.y - self.home[1]) < 0.05
    }

    /// The part being touched now, if the hand is on it.
    pub fn touching(&self) -> Option<Point3<f64>> {
        let t = self.spec.touch.get(self.next_touch)?;
        (self.dwell_left > 0.0).then(|| Point3::from(*t))
    }

    /// The index of the part being touched now (listed, then named), if the hand is on one.
    pub fn touch_index(&self) -> Option<usize> {
        self.touching().map(|_| self.next_touch)
    }

    /// Whether the walk and every touch are done.
    pub fn done(&self) -> bool {
        self.next_walk >= self.spec.walk.len() && self.next_touch >= self.spec.touch.len()
    }

    /// Where the person stands.
    pub fn position(&self) -> Point3<f64> {
        self.position
    }

    /// Advances `dt` seconds: walk to within arm's reach of the next part
    /// (standing 0.45 m from it), touch it for `dwell` seconds, go on.
    pub fn step(&mut self, dt: f64) {
        if !self.active {
            return;
        }
        if let Some(w) = self.spec.walk.get(self.next_walk).copied() {
            if self.walk_to(w, dt) {
                self.next_walk += 1;
            }
            return;
        }
        if self.done() {
            // Every touch is done: walk back home, out of the robot's way.
            self.walk_to(self.home, dt);
            return;
        }
        if self.dwell_left > 0.0 {
            self.dwell_left -= dt;
            if self.dwell_left <= 0.0 {
                self.dwell_left = 0.0;
                self.next_touch += 1;
                self.named_pending = false;
            }
            return;
        }
        let target = Point3::from(self.spec.touch[self.next_touch]);
        let flat = Vector3::new(target.x - self.position.x, target.y - self.position.y, 0.0);
        let dist = flat.norm();
        let reach = 0.45;
        if dist <= reach + 1e-6 {
            self.dwell_left = self.spec.dwell;
            return;
        }
        let stepped = (self.spec.speed * dt).min(dist - reach);
        self.move_by(flat / dist * stepped);
    }

    /// Moves by `d` unless that steps closer into the disc to keep clear
    /// of (the person waits instead); `true` when moved.
    fn move_by(&mut self, d: Vector3<f64>) -> bool {
        let next = self.position + d;
        if let Some((c, r)) = self.keep_clear {
            let from = |p: &Point3<f64>| (p.x - c[0]).hypot(p.y - c[1]);
            if from(&next) < r && from(&next) < from(&self.position) {
                return false;
            }
        }
        self.position = next;
        true
    }

    /// Whether something hides the hand from `cam`: the first thing the
    /// ray meets lies more than `tolerance` before the hand (the hand ball
    /// itself is within it) and is not the person's own forearm (the last
    /// [`FOREARM_M`] of the arm that reaches to it).
    fn hand_hidden(&self, world: &World, cam: &Point3<f64>, hand: &Point3<f64>, tolerance: f64) -> bool {
        let d = hand - cam;
        let dist = d.norm();
        if dist <= tolerance {
            return false;
        }
        let dir = d / dist;
        let Some(hit) = world.cast_ray(cam, &dir, dist).filter(|h| h.toi < dist - tolerance) else { return false };
        let at = cam + dir * hit.toi;
        let shoulder = right_shoulder(self.position);
        let arm = hand - shoulder;
        let t = ((at - shoulder).dot(&arm) / arm.norm_squared()).clamp(0.0, 1.0);
        let on_arm = (at - (shoulder + arm * t)).norm() <= ARM_RADIUS_M + 1e-3;
        !(on_arm && (1.0 - t) * arm.norm() <= FOREARM_M)
    }

    /// One step towards `to`; `true` once there.
    fn walk_to(&mut self, to: [f64; 2], dt: f64) -> bool {
        let d = Vector3::new(to[0] - self.position.x, to[1] - self.position.y, 0.0);
        let dist = d.norm();
        if dist > 1e-6 && !self.move_by(d / dist * (self.spec.speed * dt).min(dist)) {
            return false;
        }
        dist <= self.spec.speed * dt
    }

    /// The person's body, with the right hand on the part being touched.
    pub fn shapes(&self) -> Vec<Primitive> {
        let mut v = Vec::new();
        person_shapes(self.position, self.touching(), &mut v);
        v
    }

    /// The right hand's position.
    pub fn hand(&self) -> Point3<f64> {
        self.touching().unwrap_or(rest_hand(self.position))
    }

    /// What a pose detector sees of the right hand in this camera: its
    /// pixel with Gaussian noise and a confidence, or `None` when the hand
    /// is out of view or hidden behind something (`world` holds the
    /// person's own shapes: their body hides the hand, their forearm does
    /// not, see [`FOREARM_M`]).
    pub fn detect_hand(&self, world: &World, rig: &CameraRig, index: u64) -> Option<HandKeypoint> {
        let hand = self.hand();
        let p_c = rig.t_map_camera.inverse() * hand;
        let (u, v) = rig.intrinsics.project(&p_c)?;
        let cam = Point3::from(rig.t_map_camera.translation.vector);
        // The hand ball has radius 0.045: a hit within that of its centre is the hand.
        if self.hand_hidden(world, &cam, &hand, 0.06) {
            return None;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(0x4a4d ^ index);
        let noise = Normal::new(0.0, self.spec.keypoint_noise_px.max(1e-9)).expect("finite");
        let (du, dv) = (noise.sample(&mut rng), noise.sample(&mut rng));
        // Farther hands are smaller and less certain.
        let confidence = (0.95 - 0.05 * p_c.z).clamp(0.3, 0.95);
        Some(HandKeypoint { u: u + du, v: v + dv, confidence: confidence as f32 })
    }
}
