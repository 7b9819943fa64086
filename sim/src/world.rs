//! Greenhouse worlds: a TOML description expanded into labelled parry3d
//! primitives, with one BVH (a parry `Compound`) for ray casting and one of
//! the blocking parts for contact.
//!
//! A row of plants is a line of pots, each with a thick stem (plant, not
//! traversable) and leaves and thin branches (plant, traversable) that reach
//! into the aisles on both sides; a row end can be overgrown, its leaves
//! spilling into the cross aisle, in another variety.

use std::path::Path;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use parry3d_f64::bounding_volume::Aabb;
use parry3d_f64::partitioning::{Bvh, BvhBuildStrategy};
use parry3d_f64::query::Ray;
use parry3d_f64::shape::{Ball, Capsule, Compound, Cuboid, Cylinder, SharedShape};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::SimError;
use crate::appearance::{Appearance, Variety};
use plantnav::frame::SemanticClass;

/// What the floor is made of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum GroundKind {
    /// Grey, smooth.
    #[default]
    Concrete,
    /// Brown with green moss.
    Soil,
}

/// A row of potted plants along a line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RowSpec {
    /// Row centre line start `[x, y]`, metres.
    pub from: [f64; 2],
    /// Row centre line end `[x, y]`, metres.
    pub to: [f64; 2],
    /// Distance between plants, metres.
    #[serde(default = "default_spacing")]
    pub spacing: f64,
    /// Plant height, metres.
    #[serde(default = "default_height")]
    pub height: f64,
    /// How far leaves reach from the row centre line, metres.
    #[serde(default = "default_reach")]
    pub leaf_reach: f64,
    /// The row's variety.
    #[serde(default)]
    pub variety: Variety,
    /// Leaves spilling over the `to` end of the row, metres beyond it (0 = none).
    #[serde(default)]
    pub end_overgrowth: f64,
    /// Variety of the overgrowth (default: the row's).
    #[serde(default)]
    pub end_variety: Option<Variety>,
}

impl RowSpec {
    /// The variety of the leaves spilling over the row's end, if any do.
    pub fn overgrowth_variety(&self) -> Option<Variety> {
        (self.end_overgrowth > 0.0).then(|| self.end_variety.unwrap_or(self.variety))
    }
}

fn default_spacing() -> f64 {
    0.5
}
fn default_height() -> f64 {
    1.1
}
fn default_reach() -> f64 {
    0.45
}

/// Positions in a world lie within this of the origin, metres.
pub const MAX_EXTENT_M: f64 = 1000.0;

/// Sizes (of objects, rows' spacing and reach, overgrowth) are at most this, metres.
pub const MAX_SIZE_M: f64 = 100.0;
/// The smallest size of a part, metres: below a millimetre the geometry
/// degenerates (subnormal extents) and nothing real is that thin.
pub const MIN_SIZE_M: f64 = 0.001;
/// The shortest row or pipe, metres: it needs a direction.
pub const MIN_LENGTH_M: f64 = 0.01;

/// The lowest plant row: a plant grows out of a 0.26 m pot, metres.
pub const MIN_ROW_HEIGHT_M: f64 = 0.35;

/// The most rows and objects a world may hold.
pub const MAX_PARTS: usize = 10_000;

/// What a primitive is part of: the ground-truth kind behind its class,
/// so that a report can say which kind of real obstacle a head gets wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Part {
    /// Leaves and thin branches (plant, traversable).
    Leaf,
    /// A thick stem (plant, not traversable).
    Stem,
    /// A pot, in a row or on its own.
    Pot,
    /// A box or crate.
    Box,
    /// A heating pipe or rail.
    Pipe,
    /// A shelf's legs and boards.
    Shelf,
    /// A person's body, arms and hands.
    Person,
}

impl Part {
    /// All parts, in a fixed order (index = label value in datasets).
    pub const ALL: [Part; 7] = [Part::Leaf, Part::Stem, Part::Pot, Part::Box, Part::Pipe, Part::Shelf, Part::Person];

    /// The part's name in files and tables.
    pub fn name(self) -> &'static str {
        match self {
            Part::Leaf => "leaf",
            Part::Stem => "stem",
            Part::Pot => "pot",
            Part::Box => "box",
            Part::Pipe => "pipe",
            Part::Shelf => "shelf",
            Part::Person => "person",
        }
    }

    /// Its ground-truth class.
    pub fn class(self) -> SemanticClass {
        match self {
            Part::Leaf | Part::Stem => SemanticClass::Plant,
            _ => SemanticClass::ArtificialObject,
        }
    }

    /// Whether the robot can push through it (leaves only).
    pub fn traversable(self) -> bool {
        self == Part::Leaf
    }

    /// Index in [`Part::ALL`].
    pub fn index(self) -> u8 {
        Part::ALL.iter().position(|&p| p == self).unwrap_or(0) as u8
    }
}

/// A man-made object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ObjectSpec {
    /// A box standing on the floor.
    Box {
        /// Centre of its footprint `[x, y]`, metres.
        at: [f64; 2],
        /// `[length, width, height]`, metres.
        size: [f64; 3],
        /// Heading, degrees.
        #[serde(default)]
        yaw_deg: f64,
    },
    /// A wall of the building: built structure, so a surveyed map shows
    /// it (`fixed`), unlike a box. It looks like a box.
    Wall {
        /// Centre of its footprint `[x, y]`, metres.
        at: [f64; 2],
        /// `[length, width, height]`, metres.
        size: [f64; 3],
        /// Heading, degrees.
        #[serde(default)]
        yaw_deg: f64,
    },
    /// A horizontal heating pipe or rail.
    Pipe {
        /// Start `[x, y, z]`, metres.
        from: [f64; 3],
        /// End `[x, y, z]`, metres.
        to: [f64; 3],
        /// Radius, metres.
        radius: f64,
    },
    /// A shelf: four legs and two boards.
    Shelf {
        /// Centre of its footprint `[x, y]`, metres.
        at: [f64; 2],
        /// `[length, width, height]`, metres.
        size: [f64; 3],
        /// Heading, degrees.
        #[serde(default)]
        yaw_deg: f64,
    },
    /// An empty pot.
    Pot {
        /// Centre `[x, y]`, metres.
        at: [f64; 2],
    },
    /// A person standing still.
    Person {
        /// Where they stand `[x, y]`, metres.
        at: [f64; 2],
    },
}

/// The world file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldSpec {
    /// Seed for the plants' random shapes.
    #[serde(default)]
    pub seed: u64,
    /// The floor.
    #[serde(default)]
    pub ground: GroundKind,
    /// Plant rows.
    #[serde(default)]
    pub rows: Vec<RowSpec>,
    /// Man-made objects.
    #[serde(default)]
    pub objects: Vec<ObjectSpec>,
}

/// One labelled shape of the world.
#[derive(Clone)]
pub struct Primitive {
    /// Pose of the shape in the map frame.
    pub pose: Isometry3<f64>,
    /// The shape.
    pub shape: SharedShape,
    /// Ground-truth class.
    pub class: SemanticClass,
    /// Whether the robot can push through it.
    pub traversable: bool,
    /// How it looks.
    pub appearance: Appearance,
    /// What kind of thing it is a part of.
    pub part: Part,
    /// Part of the greenhouse's built structure (row pots and stems, pipes),
    /// which a surveyed map would show; boxes, shelves and people are not.
    pub fixed: bool,
}

/// What a ray hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayHit {
    /// Distance along the (unit) ray, metres.
    pub toi: f64,
    /// Surface normal at the hit, map frame.
    pub normal: Vector3<f64>,
    /// Index into [`World::primitives`], `None` for the ground.
    pub primitive: Option<usize>,
}

impl RayHit {
    /// Whether a hit at `toi` on primitive `i` wins over this one: nearer,
    /// or as near with a lower index (so the BVH's shape never decides).
    pub(crate) fn beaten_by(&self, toi: f64, i: usize) -> bool {
        (toi, i) < (self.toi, self.primitive.unwrap_or(usize::MAX))
    }
}

/// A world ready for ray casting and contact queries.
pub struct World {
    /// The floor.
    pub ground: GroundKind,
    primitives: Vec<Primitive>,
    aabbs: Vec<Aabb>,
    bvh: Bvh,
    blocking: Option<Compound>,
}

impl std::fmt::Debug for World {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("World").field("ground", &self.ground).field("primitives", &self.primitives.len()).finish()
    }
}

fn pose_at(p: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), UnitQuaternion::identity())
}

/// A pose whose local y axis (parry's cylinder and capsule axis) points along `dir`.
fn pose_along(centre: Point3<f64>, dir: Vector3<f64>) -> Isometry3<f64> {
    let rot = UnitQuaternion::rotation_between(&Vector3::y(), &dir)
        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI));
    Isometry3::from_parts(Translation3::from(centre.coords), rot)
}

impl WorldSpec {
    /// Reads a world file; errors name the file and the field.
    pub fn load(path: &Path) -> Result<Self, SimError> {
        crate::read_toml(path)
    }

    /// Checks sizes and counts; the error names the field.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |field: String, message: String| Err(SimError::Invalid { field, message });
        if self.rows.len() + self.objects.len() > MAX_PARTS {
            return bad(
                "rows/objects".into(),
                format!("{} in all: at most {MAX_PARTS}", self.rows.len() + self.objects.len()),
            );
        }
        // Every position within MAX_EXTENT_M of the origin, every size within MAX_SIZE_M.
        let place = |field: String, p: &[f64]| -> Result<(), SimError> {
            if p.iter().all(|v| v.is_finite() && v.abs() <= MAX_EXTENT_M) {
                Ok(())
            } else {
                bad(field, format!("{p:?} must be finite and within {MAX_EXTENT_M} m of the origin"))
            }
        };
        for (i, r) in self.rows.iter().enumerate() {
            place(format!("rows[{i}].from"), &r.from)?;
            place(format!("rows[{i}].to"), &r.to)?;
            for (name, v) in [("spacing", r.spacing), ("height", r.height), ("leaf_reach", r.leaf_reach)] {
                if !(v.is_finite() && (MIN_SIZE_M..=MAX_SIZE_M).contains(&v)) {
                    return bad(format!("rows[{i}].{name}"), format!("{v} must be in [{MIN_SIZE_M}, {MAX_SIZE_M}] m"));
                }
            }
            if r.height < MIN_ROW_HEIGHT_M {
                return bad(
                    format!("rows[{i}].height"),
                    format!("{} must be at least {MIN_ROW_HEIGHT_M} m (a plant grows out of a 0.26 m pot)", r.height),
                );
            }
            if !(r.end_overgrowth.is_finite() && (0.0..=MAX_SIZE_M).contains(&r.end_overgrowth)) {
                return bad(
                    format!("rows[{i}].end_overgrowth"),
                    format!("{} must be in [0, {MAX_SIZE_M}] m", r.end_overgrowth),
                );
            }
            // A row of 1e-320 m had no direction and broke parry3d's BVH.
            let len = (r.to[0] - r.from[0]).hypot(r.to[1] - r.from[1]);
            if !(len.is_finite() && len >= MIN_LENGTH_M) || len / r.spacing > 10_000.0 {
                return bad(
                    format!("rows[{i}]"),
                    format!(
                        "from..to of length {len:e} m must be at least {MIN_LENGTH_M} m and at most 10 000 spacings"
                    ),
                );
            }
        }
        for (i, o) in self.objects.iter().enumerate() {
            match o {
                ObjectSpec::Box { at, yaw_deg, .. }
                | ObjectSpec::Wall { at, yaw_deg, .. }
                | ObjectSpec::Shelf { at, yaw_deg, .. } => {
                    place(format!("objects[{i}].at"), at)?;
                    place(format!("objects[{i}].yaw_deg"), &[*yaw_deg])?;
                }
                ObjectSpec::Pipe { from, to, .. } => {
                    place(format!("objects[{i}].from"), from)?;
                    place(format!("objects[{i}].to"), to)?;
                }
                ObjectSpec::Pot { at } | ObjectSpec::Person { at } => place(format!("objects[{i}].at"), at)?,
            }
            let sizes: Vec<(&str, f64)> = match o {
                ObjectSpec::Box { size, .. } | ObjectSpec::Wall { size, .. } | ObjectSpec::Shelf { size, .. } => {
                    vec![("size[0]", size[0]), ("size[1]", size[1]), ("size[2]", size[2])]
                }
                ObjectSpec::Pipe { radius, from, to } => {
                    let len = Vector3::from(*to) - Vector3::from(*from);
                    vec![("radius", *radius), ("length", len.norm())]
                }
                ObjectSpec::Pot { .. } | ObjectSpec::Person { .. } => vec![],
            };
            for (name, v) in sizes {
                let min = if name == "length" { MIN_LENGTH_M } else { MIN_SIZE_M };
                if !(v.is_finite() && (min..=MAX_SIZE_M).contains(&v)) {
                    return bad(format!("objects[{i}].{name}"), format!("{v} must be in [{min}, {MAX_SIZE_M}] m"));
                }
            }
        }
        Ok(())
    }

    /// Expands the description into primitives (deterministic by `seed`).
    pub fn build(&self) -> Result<World, SimError> {
        self.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let mut prims = Vec::new();
        for row in &self.rows {
            build_row(row, &mut rng, &mut prims);
        }
        for o in &self.objects {
            build_object(o, &mut prims);
        }
        World::new(self.ground, prims)
    }
}

fn push(prims: &mut Vec<Primitive>, pose: Isometry3<f64>, shape: SharedShape, part: Part, appearance: Appearance) {
    let (class, traversable) = (part.class(), part.traversable());
    prims.push(Primitive { pose, shape, class, traversable, appearance, part, fixed: false });
}

/// Marks the primitives pushed since `from` as fixed structure.
fn mark_fixed(prims: &mut [Primitive], from: usize) {
    for p in &mut prims[from..] {
        p.fixed = true;
    }
}

fn pot(prims: &mut Vec<Primitive>, x: f64, y: f64, colour: [f32; 3]) {
    let pose = pose_along(Point3::new(x, y, 0.13), Vector3::z());
    push(prims, pose, SharedShape::new(Cylinder::new(0.13, 0.14)), Part::Pot, Appearance::plain(colour));
}

/// Leaves: a cluster of flattened balls around `centre` (traversable).
fn leaf_cluster(prims: &mut Vec<Primitive>, rng: &mut ChaCha8Rng, centre: Point3<f64>, spread: f64, variety: Variety) {
    for _ in 0..2 {
        let offset = Vector3::new(
            rng.random_range(-spread..spread),
            rng.random_range(-spread..spread),
            rng.random_range(-0.08..0.08),
        );
        let r = rng.random_range(0.08..0.13);
        let c = centre + offset;
        if c.z - r > 0.02 {
            push(
                prims,
                pose_at([c.x, c.y, c.z]),
                SharedShape::new(Ball::new(r)),
                Part::Leaf,
                Appearance::leaf(variety),
            );
        }
    }
}

fn build_row(row: &RowSpec, rng: &mut ChaCha8Rng, prims: &mut Vec<Primitive>) {
    let a = Vector3::new(row.from[0], row.from[1], 0.0);
    let b = Vector3::new(row.to[0], row.to[1], 0.0);
    let along = (b - a).normalize();
    let side = Vector3::new(-along.y, along.x, 0.0);
    let n = ((b - a).norm() / row.spacing).floor() as usize + 1;
    let pot_colours = [[0.35, 0.20, 0.12], [0.15, 0.15, 0.15], [0.20, 0.32, 0.18]];
    for i in 0..n {
        let base = a + along * (i as f64 * row.spacing);
        let first = prims.len();
        pot(prims, base.x, base.y, pot_colours[i % pot_colours.len()]);
        // Thick stem from the pot to the top: not traversable.
        let h = row.height * rng.random_range(0.85..1.0);
        let stem_centre = Point3::new(base.x, base.y, 0.26 + (h - 0.26) / 2.0);
        push(
            prims,
            pose_along(stem_centre, Vector3::z()),
            SharedShape::new(Cylinder::new((h - 0.26) / 2.0, 0.025)),
            Part::Stem,
            Appearance::stem(row.variety),
        );
        mark_fixed(prims, first);
        // Branches and leaves reaching into both aisles.
        for level in 0..3 {
            let z = 0.35 + (h - 0.35) * (f64::from(level) + 0.5) / 3.0;
            for s in [-1.0, 1.0] {
                let reach = row.leaf_reach * rng.random_range(0.6..1.0);
                let tip = Point3::new(base.x, base.y, z) + side * (s * reach) + along * rng.random_range(-0.1..0.1);
                let from = Point3::new(base.x, base.y, z - 0.05);
                push(
                    prims,
                    Isometry3::identity(),
                    SharedShape::new(Capsule::new(from, tip, 0.008)),
                    Part::Leaf,
                    Appearance::leaf(row.variety),
                );
                leaf_cluster(prims, rng, tip, 0.08, row.variety);
            }
        }
    }
    if let Some(variety) = row.overgrowth_variety() {
        let end = b + along * 0.15;
        let steps = (row.end_overgrowth / 0.15).ceil() as usize;
        for k in 0..steps {
            for s in [-1.0, 0.0, 1.0] {
                let c = end + along * (k as f64 * 0.15) + side * (s * row.leaf_reach * 0.8);
                for z in [0.3, 0.6] {
                    let jitter = rng.random_range(-0.05..0.05);
                    leaf_cluster(prims, rng, Point3::new(c.x, c.y, z + jitter), 0.1, variety);
                }
                // Thin trailing branches, traversable.
                let from = Point3::new(b.x, b.y, 0.5);
                push(
                    prims,
                    Isometry3::identity(),
                    SharedShape::new(Capsule::new(from, Point3::new(c.x, c.y, 0.4), 0.006)),
                    Part::Leaf,
                    Appearance::leaf(variety),
                );
            }
        }
    }
}

fn build_object(o: &ObjectSpec, prims: &mut Vec<Primitive>) {
    match *o {
        ObjectSpec::Box { at, size, yaw_deg } | ObjectSpec::Wall { at, size, yaw_deg } => {
            let pose = Isometry3::new(Vector3::new(at[0], at[1], size[2] / 2.0), Vector3::z() * yaw_deg.to_radians());
            push(
                prims,
                pose,
                SharedShape::new(Cuboid::new(Vector3::from(size) / 2.0)),
                Part::Box,
                Appearance::plain([0.55, 0.42, 0.25]),
            );
            if matches!(o, ObjectSpec::Wall { .. }) {
                let last = prims.len() - 1;
                mark_fixed(prims, last);
            }
        }
        ObjectSpec::Pipe { from, to, radius } => {
            let (f, t) = (Point3::from(from), Point3::from(to));
            push(
                prims,
                Isometry3::identity(),
                SharedShape::new(Capsule::new(f, t, radius)),
                Part::Pipe,
                Appearance::plain([0.70, 0.70, 0.72]),
            );
            let last = prims.len() - 1;
            mark_fixed(prims, last);
        }
        ObjectSpec::Shelf { at, size, yaw_deg } => {
            let frame = Isometry3::new(Vector3::new(at[0], at[1], 0.0), Vector3::z() * yaw_deg.to_radians());
            let (l, w, h) = (size[0] / 2.0, size[1] / 2.0, size[2]);
            let metal = Appearance::plain([0.40, 0.42, 0.45]);
            for (sx, sy) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
                let leg = frame * pose_at([sx * (l - 0.02), sy * (w - 0.02), h / 2.0]);
                push(prims, leg, SharedShape::new(Cuboid::new(Vector3::new(0.02, 0.02, h / 2.0))), Part::Shelf, metal);
            }
            for z in [h * 0.45, h - 0.02] {
                push(
                    prims,
                    frame * pose_at([0.0, 0.0, z]),
                    SharedShape::new(Cuboid::new(Vector3::new(l, w, 0.02))),
                    Part::Shelf,
                    Appearance::plain([0.60, 0.50, 0.35]),
                );
            }
        }
        ObjectSpec::Pot { at } => pot(prims, at[0], at[1], [0.35, 0.20, 0.12]),
        ObjectSpec::Person { at } => person_shapes(Point3::new(at[0], at[1], 0.0), None, prims),
    }
}

/// Where a standing person's right hand hangs at rest.
pub fn rest_hand(feet: Point3<f64>) -> Point3<f64> {
    Point3::new(feet.x + 0.05, feet.y - 0.25, 0.85)
}

/// The radius of a person's arms, metres.
pub const ARM_RADIUS_M: f64 = 0.045;

/// Where a standing person's right shoulder is (the touching arm starts there).
pub fn right_shoulder(feet: Point3<f64>) -> Point3<f64> {
    Point3::new(feet.x, feet.y - 0.22, 1.42)
}

/// A standing person at `feet` (legs, torso, head, arms; artificial_object,
/// not traversable); with `hand`, the right arm reaches to that point.
pub fn person_shapes(feet: Point3<f64>, hand: Option<Point3<f64>>, prims: &mut Vec<Primitive>) {
    let clothes = Appearance::plain([0.20, 0.25, 0.45]);
    let skin = Appearance::plain([0.80, 0.62, 0.50]);
    let at = |dx: f64, dy: f64, z: f64| Point3::new(feet.x + dx, feet.y + dy, z);
    for dy in [-0.1, 0.1] {
        push(
            prims,
            Isometry3::identity(),
            SharedShape::new(Capsule::new(at(0.0, dy, 0.08), at(0.0, dy, 0.85), 0.08)),
            Part::Person,
            clothes,
        );
    }
    push(
        prims,
        Isometry3::identity(),
        SharedShape::new(Capsule::new(at(0.0, 0.0, 0.95), at(0.0, 0.0, 1.40), 0.18)),
        Part::Person,
        clothes,
    );
    push(prims, pose_at([feet.x, feet.y, 1.68]), SharedShape::new(Ball::new(0.11)), Part::Person, skin);
    let shoulder = right_shoulder(feet);
    let hand = hand.unwrap_or(rest_hand(feet));
    push(
        prims,
        Isometry3::identity(),
        SharedShape::new(Capsule::new(shoulder, hand, ARM_RADIUS_M)),
        Part::Person,
        clothes,
    );
    push(
        prims,
        Isometry3::identity(),
        SharedShape::new(Capsule::new(at(0.0, 0.22, 1.42), at(0.05, 0.25, 0.85), ARM_RADIUS_M)),
        Part::Person,
        clothes,
    );
    push(prims, pose_at([hand.x, hand.y, hand.z]), SharedShape::new(Ball::new(0.045)), Part::Person, skin);
}

/// Entry distance of a ray into a box (slab test with a precomputed
/// inverse direction), `f64::MAX` when it misses or enters beyond `max`:
/// parry's general AABB cast was most of the frame time.
#[inline]
pub(crate) fn slab(o: &Point3<f64>, inv_d: &Vector3<f64>, mins: &Point3<f64>, maxs: &Point3<f64>, max: f64) -> f64 {
    let (mut t0, mut t1) = (0.0f64, max);
    for a in 0..3 {
        let (ta, tb) = ((mins[a] - o[a]) * inv_d[a], (maxs[a] - o[a]) * inv_d[a]);
        // min/max ignore the NaN of 0 · ∞ (a ray in a slab's plane).
        t0 = t0.max(ta.min(tb));
        t1 = t1.min(ta.max(tb));
    }
    if t0 <= t1 { t0 } else { f64::MAX }
}

/// Ray (unit `d`) against a ball: the first `t ≥ 0` and the normal.
fn ray_ball(o: &Point3<f64>, d: &Vector3<f64>, c: &Point3<f64>, r: f64) -> Option<(f64, Vector3<f64>)> {
    let oc = o - c;
    let b = d.dot(&oc);
    let q = oc.norm_squared() - r * r;
    if q <= 0.0 {
        return Some((0.0, -d));
    }
    let h = b * b - q;
    if h < 0.0 {
        return None;
    }
    let t = -b - h.sqrt();
    (t >= 0.0).then(|| (t, (oc + d * t) / r))
}

/// Ray (unit `d`) against the capsule around segment `a`–`b`: the first
/// `t ≥ 0` and the outward normal (Quílez's closed form).
fn ray_capsule(
    o: &Point3<f64>,
    d: &Vector3<f64>,
    a: &Point3<f64>,
    b: &Point3<f64>,
    r: f64,
) -> Option<(f64, Vector3<f64>)> {
    let ba = b - a;
    let oa = o - a;
    let closest_normal = |t: f64| {
        let p = o + d * t;
        let s = ((p - a).dot(&ba) / ba.norm_squared()).clamp(0.0, 1.0);
        (p - (a + ba * s)).normalize()
    };
    let (baba, bard, baoa) = (ba.norm_squared(), ba.dot(d), ba.dot(&oa));
    let (rdoa, oaoa) = (d.dot(&oa), oa.norm_squared());
    // Inside: hit at once.
    let s0 = (baoa / baba).clamp(0.0, 1.0);
    if (oa - ba * s0).norm_squared() <= r * r {
        return Some((0.0, -d));
    }
    let qa = baba - bard * bard;
    let qb = baba * rdoa - baoa * bard;
    let qc = baba * oaoa - baoa * baoa - r * r * baba;
    let h = qb * qb - qa * qc;
    if h >= 0.0 && qa > 1e-12 {
        let t = (-qb - h.sqrt()) / qa;
        let y = baoa + t * bard;
        if y > 0.0 && y < baba {
            return (t >= 0.0).then(|| (t, closest_normal(t)));
        }
    }
    // The end spheres.
    let mut best: Option<f64> = None;
    for c in [a, b] {
        let oc = o - c;
        let hb = d.dot(&oc);
        let hc = oc.norm_squared() - r * r;
        let hh = hb * hb - hc;
        if hh >= 0.0 {
            let t = -hb - hh.sqrt();
            if t >= 0.0 && best.is_none_or(|b| t < b) {
                best = Some(t);
            }
        }
    }
    best.map(|t| (t, closest_normal(t)))
}

/// Ray (local frame) against a cylinder along local y: the first `t ≥ 0`
/// and the local outward normal.
fn ray_cylinder(o: &Point3<f64>, d: &Vector3<f64>, half_height: f64, r: f64) -> Option<(f64, Vector3<f64>)> {
    if o.y.abs() <= half_height && o.x * o.x + o.z * o.z <= r * r {
        return Some((0.0, -d));
    }
    let mut best: Option<(f64, Vector3<f64>)> = None;
    let mut consider = |t: f64, n: Vector3<f64>| {
        if t >= 0.0 && best.is_none_or(|b| t < b.0) {
            best = Some((t, n));
        }
    };
    let qa = d.x * d.x + d.z * d.z;
    if qa > 1e-12 {
        let qb = o.x * d.x + o.z * d.z;
        let qc = o.x * o.x + o.z * o.z - r * r;
        let h = qb * qb - qa * qc;
        if h >= 0.0 {
            let t = (-qb - h.sqrt()) / qa;
            let p = o + d * t;
            if p.y.abs() <= half_height {
                consider(t, Vector3::new(p.x, 0.0, p.z) / r);
            }
        }
    }
    if d.y.abs() > 1e-12 {
        for cap in [-half_height, half_height] {
            let t = (cap - o.y) / d.y;
            let p = o + d * t;
            if p.x * p.x + p.z * p.z <= r * r {
                consider(t, Vector3::new(0.0, cap.signum(), 0.0));
            }
        }
    }
    best
}

impl World {
    /// A world from primitives (the ground is implicit at z = 0).
    pub fn new(ground: GroundKind, primitives: Vec<Primitive>) -> Result<Self, SimError> {
        let parts = |f: &dyn Fn(&Primitive) -> bool| -> Vec<(Isometry3<f64>, SharedShape)> {
            primitives.iter().filter(|p| f(p)).map(|p| (p.pose, p.shape.clone())).collect()
        };
        let blocking = parts(&|p| !p.traversable);
        let aabbs: Vec<_> = primitives.iter().map(|p| p.shape.compute_aabb(&p.pose)).collect();
        Ok(Self {
            ground,
            bvh: Bvh::from_leaves(BvhBuildStrategy::Binned, &aabbs),
            aabbs,
            blocking: (!blocking.is_empty()).then(|| Compound::new(blocking)),
            primitives,
        })
    }

    /// Every primitive.
    pub fn primitives(&self) -> &[Primitive] {
        &self.primitives
    }

    /// First hit of a ray (unit direction) within `max_toi`, the ground included.
    ///
    /// The broad phase is the compound's BVH; capsules and cylinders are
    /// intersected in closed form (parry casts them by GJK, four times slower).
    pub fn cast_ray(&self, origin: &Point3<f64>, dir: &Vector3<f64>, max_toi: f64) -> Option<RayHit> {
        let ray = Ray::new(*origin, *dir);
        let inv_dir = dir.map(|v| 1.0 / v);
        // The ground first: its distance bounds the BVH search.
        let mut best = Self::ground_hit(origin, dir, max_toi);
        let limit = best.map_or(max_toi, |h| h.toi);
        // Equal times of impact (a camera inside overlapping leaves hits
        // them all at 0) go to the lowest index, so the answer does not
        // depend on the BVH's shape, which every other primitive changes.
        // Nodes are offered one step early so that a tie is still visited.
        // The nearest hit so far with its normal, so that the winner is
        // not intersected a second time for it.
        let nearest: std::cell::Cell<Option<RayHit>> = std::cell::Cell::new(None);
        if !self.primitives.is_empty() {
            self.bvh.find_best(
                limit,
                |node, best| slab(&ray.origin, &inv_dir, &node.mins(), &node.maxs(), best).next_down(),
                |i, best| {
                    let (toi, normal) = self.cast_primitive(i as usize, &ray, best)?;
                    let i = i as usize;
                    let closer = nearest.get().is_none_or(|n| n.beaten_by(toi, i));
                    if toi < limit && closer {
                        nearest.set(Some(RayHit { toi, normal, primitive: Some(i) }));
                    }
                    Some(toi)
                },
            );
        }
        if let Some(hit) = nearest.get() {
            best = Some(hit);
        }
        best
    }

    /// Where a ray (unit direction) meets the ground (z = 0) within `max_toi`.
    pub(crate) fn ground_hit(origin: &Point3<f64>, dir: &Vector3<f64>, max_toi: f64) -> Option<RayHit> {
        let t = -origin.z / dir.z;
        (dir.z < 0.0 && origin.z > 0.0 && t < max_toi).then(|| RayHit { toi: t, normal: Vector3::z(), primitive: None })
    }

    /// Every primitive's bounding box, by index.
    pub(crate) fn aabbs(&self) -> &[Aabb] {
        &self.aabbs
    }

    /// The bounding volume hierarchy over [`aabbs`](Self::aabbs).
    pub(crate) fn bvh(&self) -> &Bvh {
        &self.bvh
    }

    /// Time of impact and normal of a ray on primitive `i` (solid: a ray
    /// starting inside hits at 0).
    pub(crate) fn cast_primitive(&self, i: usize, ray: &Ray, max_toi: f64) -> Option<(f64, Vector3<f64>)> {
        let p = &self.primitives[i];
        let hit = if let Some(b) = p.shape.as_ball() {
            ray_ball(&ray.origin, &ray.dir, &Point3::from(p.pose.translation.vector), b.radius)
        } else if let Some(c) = p.shape.as_capsule() {
            let (a, b) = (p.pose * c.segment.a, p.pose * c.segment.b);
            ray_capsule(&ray.origin, &ray.dir, &a, &b, c.radius)
        } else if let Some(c) = p.shape.as_cylinder() {
            let o = p.pose.inverse_transform_point(&ray.origin);
            let d = p.pose.inverse_transform_vector(&ray.dir);
            ray_cylinder(&o, &d, c.half_height, c.radius).map(|(t, n)| (t, p.pose * n))
        } else {
            p.shape.cast_ray_and_get_normal(&p.pose, ray, max_toi, true).map(|h| (h.time_of_impact, h.normal))
        };
        hit.filter(|h| h.0 <= max_toi)
    }

    /// Whether a shape at `pose` touches anything that is not traversable.
    pub fn blocks(&self, shape: &dyn parry3d_f64::shape::Shape, pose: &Isometry3<f64>) -> bool {
        self.blocking.as_ref().is_some_and(|c| {
            parry3d_f64::query::intersection_test(pose, shape, &Isometry3::identity(), c).unwrap_or(true)
        })
    }

    /// Per non-traversable primitive that a shape at `pose` touches, its
    /// index and the point on its surface nearest the shape (map frame).
    pub fn contact_points(
        &self,
        shape: &dyn parry3d_f64::shape::Shape,
        pose: &Isometry3<f64>,
    ) -> Vec<(usize, Point3<f64>)> {
        self.primitives
            .iter()
            .enumerate()
            .filter(|(_, q)| !q.traversable)
            .filter_map(|(k, q)| {
                let c = parry3d_f64::query::contact(pose, shape, &q.pose, &*q.shape, 0.0).ok().flatten()?;
                Some((k, c.point2))
            })
            .collect()
    }

    /// The non-traversable primitives that hold the vertical line at `(x, y)`
    /// somewhere between `z_min` and `z_max` (tested every centimetre).
    pub fn primitives_at(&self, x: f64, y: f64, (z_min, z_max): (f64, f64)) -> Vec<usize> {
        let steps = ((z_max - z_min) / 0.01).floor().max(0.0) as usize;
        (0..self.primitives.len())
            .filter(|&k| {
                let q = &self.primitives[k];
                !q.traversable
                    && (0..=steps).any(|s| q.shape.contains_point(&q.pose, &Point3::new(x, y, z_min + s as f64 * 0.01)))
            })
            .collect()
    }

    /// Whether the point is inside a non-traversable primitive.
    pub fn point_blocked(&self, p: &Point3<f64>) -> bool {
        self.primitives.iter().any(|q| !q.traversable && q.shape.contains_point(&q.pose, p))
    }

    /// Whether the ray from `origin` reaches `target` before hitting anything else
    /// (within `tolerance` metres of it).
    pub fn visible(&self, origin: &Point3<f64>, target: &Point3<f64>, tolerance: f64) -> bool {
        let d = target - origin;
        let dist = d.norm();
        if dist <= tolerance {
            return true;
        }
        self.cast_ray(origin, &(d / dist), dist).is_none_or(|h| h.toi >= dist - tolerance)
    }

    /// A copy with extra primitives (a person who moves, say).
    pub fn with_extra(&self, extra: &[Primitive]) -> Result<World, SimError> {
        let mut p = self.primitives.clone();
        p.extend_from_slice(extra);
        World::new(self.ground, p)
    }

    /// A surveyed map of the fixed structure, as a nav2 static layer would
    /// load it: cells whose column between `z_min` and `z_max` touches a
    /// fixed, non-traversable primitive are occupied (100), all others free (0).
    pub fn fixed_structure_map(
        &self,
        g: &plantnav::costmap::CostmapGeometry,
        z_min: f64,
        z_max: f64,
    ) -> plantnav::costmap::OccupancyGridData {
        let data = self.cells_touching(g, (z_min, z_max), |p| p.fixed && !p.traversable, g.resolution / 2.0);
        plantnav::costmap::OccupancyGridData {
            geometry: *g,
            data: data.into_iter().map(|c| 100 * i8::from(c)).collect(),
        }
    }

    /// Per cell (row-major): whether a real obstacle (a non-traversable
    /// primitive: box, shelf, pipe, pot, stem, standing person) stands in
    /// it between `z_min` and `z_max`. `reach` is the half-width of the
    /// column tested around the cell centre: half a cell for any overlap,
    /// less for cells well inside an obstacle.
    pub fn obstacle_cells(&self, g: &plantnav::costmap::CostmapGeometry, z: (f64, f64), reach: f64) -> Vec<bool> {
        self.cells_touching(g, z, |p| !p.traversable, reach)
    }

    /// Per cell (row-major): whether its centre lies at least `depth`
    /// inside a real obstacle at some height between `z_min` and `z_max`
    /// (tested every centimetre): the cells a map must keep lethal. A
    /// cell the obstacle's rim only grazes (the round bottom of a torso
    /// at the top of the band) is not one: rays through the rest of its
    /// voxels may rightly clear it.
    pub fn inner_obstacle_cells(
        &self,
        g: &plantnav::costmap::CostmapGeometry,
        (z_min, z_max): (f64, f64),
        depth: f64,
    ) -> Vec<bool> {
        const STEP_M: f64 = 0.01;
        let steps = ((z_max - z_min) / STEP_M).floor().max(0.0) as usize;
        self.mark_cells(
            g,
            (z_min, z_max),
            |p| !p.traversable,
            |p, x, y| {
                (0..=steps).map(|k| Point3::new(x, y, z_min + k as f64 * STEP_M)).any(|at| {
                    let q = p.shape.project_point(&p.pose, &at, false);
                    q.is_inside && (q.point - at).norm() >= depth
                })
            },
        )
    }

    fn cells_touching(
        &self,
        g: &plantnav::costmap::CostmapGeometry,
        (z_min, z_max): (f64, f64),
        keep: impl Fn(&Primitive) -> bool,
        reach: f64,
    ) -> Vec<bool> {
        let half = Vector3::new(reach, reach, (z_max - z_min) / 2.0);
        let column = Cuboid::new(half);
        self.mark_cells(g, (z_min, z_max), keep, |p, x, y| {
            let pose = Isometry3::translation(x, y, z_min + half.z);
            parry3d_f64::query::intersection_test(&pose, &column, &p.pose, p.shape.as_ref()).unwrap_or(true)
        })
    }

    /// Per cell (row-major): whether `hit(primitive, x, y)` holds at the
    /// cell's centre for a kept primitive whose bounds reach the band.
    fn mark_cells(
        &self,
        g: &plantnav::costmap::CostmapGeometry,
        (z_min, z_max): (f64, f64),
        keep: impl Fn(&Primitive) -> bool,
        hit: impl Fn(&Primitive, f64, f64) -> bool,
    ) -> Vec<bool> {
        let mut data = vec![false; g.len()];
        for p in self.primitives.iter().filter(|p| keep(p)) {
            let b = p.shape.compute_aabb(&p.pose);
            if b.maxs.z < z_min || b.mins.z > z_max {
                continue;
            }
            let (i0, j0) = g.world_to_cell_unbounded(b.mins.x, b.mins.y);
            let (i1, j1) = g.world_to_cell_unbounded(b.maxs.x, b.maxs.y);
            for j in j0.max(0)..=j1.min(i64::from(g.height) - 1) {
                for i in i0.max(0)..=i1.min(i64::from(g.width) - 1) {
                    let index = g.index(i as u32, j as u32);
                    if !data[index] {
                        let (x, y) = g.cell_centre(i as u32, j as u32);
                        data[index] = hit(p, x, y);
                    }
                }
            }
        }
        data
    }

    /// The ground's look.
    pub fn ground_appearance(&self) -> Appearance {
        match self.ground {
            GroundKind::Concrete => Appearance {
                base: [0.55, 0.55, 0.52],
                accent: [0.42, 0.42, 0.40],
                texture_scale: 0.15,
                texture_contrast: 0.5,
                variety: None,
            },
            GroundKind::Soil => Appearance {
                base: [0.32, 0.24, 0.16],
                accent: [0.25, 0.32, 0.15],
                texture_scale: 0.08,
                texture_contrast: 0.7,
                variety: None,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use parry3d_f64::query::RayCast;
    use proptest::prelude::*;

    /// The campaign's bay 398: a cell whose centre is 6 mm outside a
    /// bystander's torso (its round bottom at 0.95 m), grazed by the old
    /// 1 cm test column, is not one the map must keep lethal; a cell
    /// through a leg is.
    #[test]
    fn a_cell_an_obstacles_rim_grazes_is_not_inside_it() {
        let mut prims = Vec::new();
        person_shapes(Point3::new(0.1377191487738795, -5.2352496148241325, 0.0), None, &mut prims);
        let world = World::new(GroundKind::Concrete, prims).unwrap();
        let g = plantnav::costmap::CostmapGeometry {
            origin_x: -3.091978941282615,
            origin_y: -6.156626603076167,
            resolution: 0.05,
            width: 124,
            height: 148,
        };
        let band = (0.05, 1.0);
        let cell = |x: f64, y: f64| {
            let (i, j) = g.world_to_cell(x, y).unwrap();
            g.index(i, j)
        };
        let (rim, leg) = (cell(-0.0169789, -5.1316266), cell(0.1377, -5.1353));
        let grazing = world.obstacle_cells(&g, band, g.resolution * 0.1);
        let inner = world.inner_obstacle_cells(&g, band, g.resolution * 0.1);
        assert!(grazing[rim], "the 1 cm column touches the torso's rim");
        assert!(!inner[rim], "but the cell's centre is outside the torso at every height");
        assert!(inner[leg] && grazing[leg]);
        assert!(inner.iter().zip(&grazing).all(|(i, g)| !i || *g), "inner cells are obstacle cells");
    }

    /// What the campaign report groups bays by: an end that is not
    /// overgrown has no overgrowth variety, one without its own variety
    /// has the row's.
    #[test]
    fn an_overgrown_end_has_its_own_variety_or_the_rows() {
        let row: RowSpec = toml::from_str("from = [0.0, 0.0]\nto = [0.0, 3.0]\nvariety = \"shadow\"").unwrap();
        assert_eq!(row.overgrowth_variety(), None);
        let bare = RowSpec { end_variety: Some(Variety::Flowering), ..row.clone() };
        assert_eq!(bare.overgrowth_variety(), None, "a variety without leaves is no overgrowth");
        let own = RowSpec { end_overgrowth: 0.8, ..row.clone() };
        assert_eq!(own.overgrowth_variety(), Some(Variety::Shadow));
        let other = RowSpec { end_overgrowth: 0.8, end_variety: Some(Variety::Flowering), ..row };
        assert_eq!(other.overgrowth_variety(), Some(Variety::Flowering));
    }

    proptest! {
        /// The closed forms agree with parry's own (GJK) ray casts.
        #[test]
        fn closed_form_casts_match_parry(
            o in prop::array::uniform3(-2.0f64..2.0),
            d in prop::array::uniform3(-1.0f64..1.0),
            a in prop::array::uniform3(-0.5f64..0.5),
            b in prop::array::uniform3(-0.5f64..0.5),
            r in 0.01f64..0.3,
            hh in 0.05f64..0.5,
        ) {
            let d = Vector3::from(d);
            prop_assume!(d.norm() > 0.1);
            let d = d.normalize();
            let o = Point3::from(o);
            let ray = Ray::new(o, d);
            let (a, b) = (Point3::from(a), Point3::from(b));
            prop_assume!((b - a).norm() > 1e-3);
            let ours = ray_capsule(&o, &d, &a, &b, r).map(|h| h.0);
            let theirs = Capsule::new(a, b, r).cast_local_ray(&ray, 100.0, true);
            match (ours, theirs) {
                (Some(x), Some(y)) => prop_assert!((x - y).abs() < 1e-6, "capsule {} vs {}", x, y),
                (None, None) => {}
                (x, y) => prop_assert!(false, "capsule {:?} vs {:?}", x, y),
            }
            let ours = ray_ball(&o, &d, &a, r).map(|h| h.0);
            let theirs = Ball::new(r).cast_ray(&Isometry3::translation(a.x, a.y, a.z), &ray, 100.0, true);
            match (ours, theirs) {
                (Some(x), Some(y)) => prop_assert!((x - y).abs() < 1e-6, "ball {} vs {}", x, y),
                (None, None) => {}
                (x, y) => prop_assert!(false, "ball {:?} vs {:?}", x, y),
            }
            let ours = ray_cylinder(&o, &d, hh, r).map(|h| h.0);
            let theirs = Cylinder::new(hh, r).cast_local_ray(&ray, 100.0, true);
            match (ours, theirs) {
                (Some(x), Some(y)) => prop_assert!((x - y).abs() < 1e-6, "cylinder {} vs {}", x, y),
                (None, None) => {}
                (x, y) => prop_assert!(false, "cylinder {:?} vs {:?}", x, y),
            }
        }
    }
}
