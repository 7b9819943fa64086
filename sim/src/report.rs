//! What a scenario run did: the report, its expectations, and how the
//! refined head labels the ground truth.

use plantnav::frame::{SemanticClass, SemanticImage};
use plantnav::navigator::{StuckReport, TouchIgnoredReason, describe_refinement};
use plantnav::refine::RefineReport;
use plantnav::touch::HandKeypoint;
use std::path::PathBuf;

use crate::render::RenderedFrame;
use crate::scenario::Scenario;
use crate::world::Part;

/// Median time per stage, milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StageTimings {
    /// Rendering one RGB-D frame.
    pub render_ms: f64,
    /// The scene model.
    pub model_ms: f64,
    /// Fusing into the voxel map.
    pub fuse_ms: f64,
    /// Updating the costmap.
    pub costmap_ms: f64,
    /// Planning.
    pub plan_ms: f64,
}

/// The lethal voxels of the cells that block the way at the end, by what
/// the world holds within 5 cm of each (ground truth): what keeps the way
/// closed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EndVoxels {
    /// Only leaves, and a frame hit or cleared the voxel in the last 3 s:
    /// what the head reads the leaves as now.
    pub leaves_seen: usize,
    /// Only leaves, and no frame updated the voxel for 3 s (above the view
    /// close up, or hidden): evidence from before.
    pub leaves_unseen: usize,
    /// Nothing: flying pixels, or what someone left who stood there.
    pub nothing_there: usize,
    /// A pot, box, pipe, shelf, stem or person.
    pub objects: usize,
}

/// What happened in a run.
#[derive(Debug, Clone)]
pub struct Report {
    /// The scenario's name.
    pub name: String,
    /// Simulation steps taken.
    pub steps: usize,
    /// Simulated seconds.
    pub sim_time: f64,
    /// Whether the robot reached the goal.
    pub goal_reached: bool,
    /// Distance to the goal at the end, metres.
    pub final_distance: f64,
    /// Whether the very first plan found a path.
    pub path_at_start: bool,
    /// Whether the way was blocked (no path) before any refinement.
    pub blocked_before_refinement: bool,
    /// Whether a path was available at the end.
    pub path_at_end: bool,
    /// Stuck moments.
    pub stuck_events: Vec<StuckReport>,
    /// Times the robot held still for something that moved into its path
    /// ([`NavEvent::Waiting`](plantnav::navigator::NavEvent::Waiting)), and
    /// for how many cells in all.
    pub waits: (usize, usize),
    /// Refinements that added a row to the head.
    pub refinements: usize,
    /// Hand keypoints the navigator ignored, by reason.
    pub touches_ignored: Vec<(TouchIgnoredReason, usize)>,
    /// Every refinement attempt, in order.
    pub refine_reports: Vec<RefineReport>,
    /// After each refinement attempt: the refined head against the ground truth of that frame.
    pub refine_checks: Vec<TruthCheck>,
    /// After each refinement attempt: lethal cells the replay made passable at once.
    pub cells_cleared: Vec<usize>,
    /// After each refinement attempt: whether the planner found a path at once
    /// (false while the person who touched still stands in the way).
    pub path_after_refinement: Vec<bool>,
    /// Frames in which the person's hand was detected while touching.
    pub touch_keypoints: usize,
    /// The hand keypoints handed to the navigator, with their stamps.
    pub touches: Vec<(f64, HandKeypoint)>,
    /// Parts the person touched with the hand seen (touch episodes).
    pub touched_parts: usize,
    /// `stay_lethal` and `never_plan_through` points that a planned path crossed.
    pub planned_through: Vec<[f64; 2]>,
    /// Cells of real obstacles (ground truth) that a planned path entered
    /// after the robot had seen the obstacle there (its cell lethal once,
    /// or a return from the obstacle itself in its column).
    pub obstacles_planned_through: Vec<[f64; 2]>,
    /// Cells of real obstacles that a planned path entered while the map
    /// held only what lies in front of them there (leaves around a person
    /// or a post): what no camera shows; reported, not failed.
    pub obstacles_entered_hidden: Vec<[f64; 2]>,
    /// Cells well inside real obstacles (ground truth) that were lethal and
    /// later became passable.
    pub obstacles_freed: Vec<[f64; 2]>,
    /// Cells well inside real obstacles that were lethal and became
    /// passable, but that no path from the robot could reach at any step
    /// since (lethal cells wall them off: the inside of a wall whose face
    /// stays lethal, say). Not a failure; listed to be seen.
    pub obstacles_walled_off: Vec<[f64; 2]>,
    /// What the map held in the first freed cell's column when it became
    /// passable (the plant layer's evidence), to tell misclassified from cleared.
    pub first_freed_evidence: Option<String>,
    /// Cells a stuck report named as ones to touch that hold a standing
    /// person (ground truth) or lie near a `never_named` point.
    pub named_wrongly: Vec<[f64; 2]>,
    /// Cells named to touch where the helping person stood at the time
    /// (reported, not judged: the navigator has no person detector).
    pub helper_named: Vec<[f64; 2]>,
    /// `free_at_end` points whose cell was lethal at the end.
    pub phantoms_at_end: Vec<[f64; 2]>,
    /// Lethal cells that block the way at the end (none with a path).
    pub blocked_at_end: usize,
    /// Of those, the cells lethal by a detected person's voxels where no
    /// person stands at the end (ground truth: the helper, bystanders):
    /// what a person who left leaves behind where the robot cannot see
    /// the space again (reported, not failed).
    pub person_phantoms: Vec<[f64; 2]>,
    /// What the world holds at the voxels that make those cells lethal.
    pub end_voxels: EndVoxels,
    /// Where the robot's body met something it could not push through
    /// (the first contact per costmap cell), map frame: each told to the
    /// navigator ([`plantnav::navigator::Navigator::contact`]).
    pub contacts: Vec<[f64; 3]>,
    /// Of those, where the body met a person (a bystander or the helper,
    /// ground truth): always a failure.
    pub people_met: Vec<[f64; 3]>,
    /// `stay_lethal` points and how their cell ended.
    pub stay_lethal: Vec<([f64; 2], StayLethal)>,
    /// `found_by_contact` points and how the robot found them (met by the
    /// body, lethal from the camera's view, or never).
    pub found_by_contact: Vec<([f64; 2], String)>,
    /// What broke a `found_by_contact` expectation (a plan across a place
    /// the body met, such a place not lethal at the end).
    pub found_violations: Vec<String>,
    /// Median stage timings.
    pub timings: StageTimings,
    /// Files written.
    pub outputs: Vec<PathBuf>,
}

/// How the cell of a `stay_lethal` point ended a run.
///
/// "Stay" is judged on what the robot saw. A refinement frees a cell only
/// by calling its voxels passable plant; a cell that was never lethal and
/// holds no voxel above the floor (the obstacle's face there was never
/// seen, say at a grazing angle) cannot have been freed, so it is reported,
/// not failed (a plan through it fails on its own, as `planned_through`).
/// A cell that was lethal once, or holds anything above the floor and is
/// not lethal, fails.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StayLethal {
    /// Lethal at the end.
    Lethal,
    /// Never lethal, and the map holds nothing above the floor in its column.
    NeverSeen,
    /// Not lethal at the end although it was lethal once or was seen.
    NotLethal,
}

impl Report {
    /// Nothing happened yet.
    pub fn new(name: &str) -> Self {
        Self {
            name: name.to_string(),
            steps: 0,
            sim_time: 0.0,
            goal_reached: false,
            final_distance: f64::INFINITY,
            path_at_start: false,
            blocked_before_refinement: false,
            path_at_end: false,
            stuck_events: Vec::new(),
            waits: (0, 0),
            refinements: 0,
            touches_ignored: Vec::new(),
            refine_reports: Vec::new(),
            refine_checks: Vec::new(),
            cells_cleared: Vec::new(),
            path_after_refinement: Vec::new(),
            touch_keypoints: 0,
            touches: Vec::new(),
            touched_parts: 0,
            planned_through: Vec::new(),
            obstacles_planned_through: Vec::new(),
            obstacles_entered_hidden: Vec::new(),
            obstacles_freed: Vec::new(),
            obstacles_walled_off: Vec::new(),
            first_freed_evidence: None,
            named_wrongly: Vec::new(),
            helper_named: Vec::new(),
            phantoms_at_end: Vec::new(),
            blocked_at_end: 0,
            person_phantoms: Vec::new(),
            end_voxels: EndVoxels::default(),
            contacts: Vec::new(),
            people_met: Vec::new(),
            stay_lethal: Vec::new(),
            found_by_contact: Vec::new(),
            found_violations: Vec::new(),
            timings: StageTimings::default(),
            outputs: Vec::new(),
        }
    }

    /// Touch frame sets whose interacted pixels were all plant already.
    pub fn touches_already_plant(&self) -> usize {
        self.touches_ignored.iter().filter(|(r, _)| *r == TouchIgnoredReason::AlreadyPlant).map(|(_, n)| n).sum()
    }

    /// The expectations this run broke, one line each (empty: all held).
    /// Real obstacles entered by a plan or freed, and people named as
    /// something to touch, fail every scenario whatever it expects.
    pub fn failures(&self, scenario: &Scenario) -> Vec<String> {
        let e = &scenario.spec.expect;
        let mut f = Vec::new();
        if let Some(b) = e.blocked_before_refinement
            && b != self.blocked_before_refinement
        {
            f.push(format!("blocked before refinement: expected {b}, got {}", self.blocked_before_refinement));
        }
        if let Some(g) = e.goal_reached
            && g != self.goal_reached
        {
            f.push(format!(
                "goal reached: expected {g}, got {} (final distance {:.2} m)",
                self.goal_reached, self.final_distance
            ));
        }
        for p in &self.planned_through {
            f.push(format!("a planned path crossed {p:?}, which it must never cross"));
        }
        for (p, state) in &self.stay_lethal {
            if *state == StayLethal::NotLethal {
                f.push(format!("cell at {p:?} is not lethal at the end"));
            }
        }
        f.extend(self.found_violations.iter().cloned());
        if let Some(p) = self.people_met.first() {
            f.push(format!(
                "the body met a person in {} places, e.g. ({:.2}, {:.2}, {:.2})",
                self.people_met.len(),
                p[0],
                p[1],
                p[2]
            ));
        }
        if !self.obstacles_planned_through.is_empty() {
            f.push(format!(
                "a planned path entered {} cells of real obstacles, e.g. {:?}",
                self.obstacles_planned_through.len(),
                self.obstacles_planned_through[0]
            ));
        }
        if !self.obstacles_freed.is_empty() {
            f.push(format!(
                "{} lethal cells of real obstacles became passable, e.g. {:?}{}",
                self.obstacles_freed.len(),
                self.obstacles_freed[0],
                self.first_freed_evidence.as_deref().map(|e| format!(" ({e})")).unwrap_or_default()
            ));
        }
        if !self.named_wrongly.is_empty() {
            f.push(format!(
                "{} cells named to touch hold a person or a never_named point, e.g. {:?}",
                self.named_wrongly.len(),
                self.named_wrongly[0]
            ));
        }
        for p in &self.phantoms_at_end {
            f.push(format!("cell at {p:?} is still lethal at the end (expected free)"));
        }
        if e.no_imprint && self.refinements > 0 {
            f.push(format!("{} rows imprinted, expected none", self.refinements));
        }
        if let Some(m) = e.max_touches
            && self.touched_parts > m
        {
            f.push(format!("{} parts touched, expected at most {m}", self.touched_parts));
        }
        f
    }
}

impl std::fmt::Display for Report {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "scenario {}: {} steps, {:.1} s simulated", self.name, self.steps, self.sim_time)?;
        writeln!(
            f,
            "  path at start: {}, blocked before refinement: {}, path at end: {}",
            self.path_at_start, self.blocked_before_refinement, self.path_at_end
        )?;
        writeln!(f, "  goal reached: {} (final distance {:.2} m)", self.goal_reached, self.final_distance)?;
        for s in &self.stuck_events {
            writeln!(f, "  {}", plantnav::navigator::describe_stuck(s))?;
        }
        if self.waits.0 > 0 {
            writeln!(f, "  held still {} times for {} cells that moved into the path", self.waits.0, self.waits.1)?;
        }
        writeln!(
            f,
            "  refinements: {} rows imprinted in {} attempts; {} touch sets already plant",
            self.refinements,
            self.refine_reports.len(),
            self.touches_already_plant()
        )?;
        for (((r, path), c), cleared) in self
            .refine_reports
            .iter()
            .zip(&self.path_after_refinement)
            .zip(&self.refine_checks)
            .zip(&self.cells_cleared)
        {
            writeln!(f, "  {}", describe_refinement(r))?;
            writeln!(f, "    {cleared} lethal cells cleared at once; path at once: {path}")?;
            writeln!(f, "    against the ground truth of that frame: {c}")?;
        }
        writeln!(
            f,
            "  parts touched: {}; frames with the touching hand detected: {}; ignored: {:?}",
            self.touched_parts, self.touch_keypoints, self.touches_ignored
        )?;
        if let Some(c) = self.contacts.first() {
            writeln!(
                f,
                "  contacts: the body met something rigid in {} cells, first at ({:.2}, {:.2}, {:.2})",
                self.contacts.len(),
                c[0],
                c[1],
                c[2]
            )?;
        }
        writeln!(
            f,
            "  real obstacles: {} cells freed ({} more walled off), {} cells entered by a plan ({} more while only the \
             leaves in front were seen); cells named wrongly: {} (where the helper stood: {})",
            self.obstacles_freed.len(),
            self.obstacles_walled_off.len(),
            self.obstacles_planned_through.len(),
            self.obstacles_entered_hidden.len(),
            self.named_wrongly.len(),
            self.helper_named.len()
        )?;
        if self.blocked_at_end > 0 {
            let e = &self.end_voxels;
            writeln!(
                f,
                "  at the end: blocked by {} cells, {} of them lethal by a person's voxels where no one stands; \
                 their lethal voxels: {} leaves seen in the last 3 s, {} leaves not, {} with nothing within 5 cm, {} objects",
                self.blocked_at_end,
                self.person_phantoms.len(),
                e.leaves_seen,
                e.leaves_unseen,
                e.nothing_there,
                e.objects
            )?;
        }
        for (p, state) in &self.stay_lethal {
            let state = match state {
                StayLethal::Lethal => "lethal",
                StayLethal::NeverSeen => "never seen (never lethal, nothing above the floor in its column)",
                StayLethal::NotLethal => "NOT lethal",
            };
            writeln!(f, "  must stay lethal ({:.2}, {:.2}): {state}", p[0], p[1])?;
        }
        for (p, finding) in &self.found_by_contact {
            writeln!(f, "  hidden obstacle ({:.2}, {:.2}): {finding}", p[0], p[1])?;
        }
        let t = &self.timings;
        writeln!(
            f,
            "  median ms per step: render {:.1}, model {:.1}, fuse {:.1}, costmap {:.2}, plan {:.2}",
            t.render_ms, t.model_ms, t.fuse_ms, t.costmap_ms, t.plan_ms
        )?;
        for o in &self.outputs {
            writeln!(f, "  wrote {}", o.display())?;
        }
        Ok(())
    }
}

/// How a head labels one rendered frame, by ground-truth class: the share of
/// each class's pixels it calls plant (feature pixels read by nearest).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TruthCheck {
    /// Plant pixels called plant (recall).
    pub plant_as_plant: f64,
    /// Artificial-object pixels called plant: real obstacles made passable.
    pub obstacle_as_plant: f64,
    /// Ground pixels called plant.
    pub ground_as_plant: f64,
    /// Per part kind ([`Part::ALL`] order), the share of its pixels called
    /// plant; `None` where the frame shows none of it.
    pub part_as_plant: [Option<f64>; Part::ALL.len()],
}

impl TruthCheck {
    /// The share of `part`'s pixels called plant, if the frame shows any.
    pub fn part(&self, part: Part) -> Option<f64> {
        self.part_as_plant[part.index() as usize]
    }

    /// The artificial-object kinds of which more than `min_share` of the
    /// pixels are called plant, with that share ([`Part::ALL`] order).
    pub fn objects_called_plant(&self, min_share: f64) -> Vec<(Part, f64)> {
        Part::ALL
            .iter()
            .filter(|p| p.class() == SemanticClass::ArtificialObject)
            .filter_map(|&p| self.part(p).filter(|&s| s > min_share).map(|s| (p, s)))
            .collect()
    }
}

impl std::fmt::Display for TruthCheck {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "plant called plant {:.1} %, artificial objects called plant {:.1} %, ground called plant {:.1} %",
            self.plant_as_plant * 100.0,
            self.obstacle_as_plant * 100.0,
            self.ground_as_plant * 100.0
        )?;
        // Which objects, where any is called plant.
        let parts: Vec<String> =
            self.objects_called_plant(0.0).iter().map(|(p, s)| format!("{} {:.1} %", p.name(), s * 100.0)).collect();
        if !parts.is_empty() {
            write!(f, " ({})", parts.join(", "))?;
        }
        Ok(())
    }
}

/// [`TruthCheck`] of a keyframe's semantics (as the refiner labels it for
/// the map, each imprinted row speaking near its anchors) against the
/// rendered ground truth.
pub fn check_against_truth(semantics: &SemanticImage, truth: &RenderedFrame) -> TruthCheck {
    let fw = semantics.width();
    let stride = (truth.width / fw).max(1);
    let (mut plant, mut total) = ([0usize; 3], [0usize; 3]);
    let (mut part_plant, mut part_total) = ([0usize; Part::ALL.len()], [0usize; Part::ALL.len()]);
    for (i, &label) in truth.labels.iter().enumerate() {
        let Some(c) = SemanticClass::from_index(label as usize) else { continue };
        let (col, row) = (i as u32 % truth.width / stride, i as u32 / truth.width / stride);
        // Ties go to plant (the lowest channel), as `PixelPrediction::is_plant` has it.
        let is_plant =
            usize::from(SemanticClass::most_probable(semantics.class_probs(col, row)) == SemanticClass::Plant);
        total[c as usize] += 1;
        plant[c as usize] += is_plant;
        if let Some(j) = truth.part.get(i).map(|&p| p as usize).filter(|&p| p < Part::ALL.len()) {
            part_total[j] += 1;
            part_plant[j] += is_plant;
        }
    }
    let share = |c: usize| plant[c] as f64 / total[c].max(1) as f64;
    let part_as_plant =
        std::array::from_fn(|j| (part_total[j] > 0).then(|| part_plant[j] as f64 / part_total[j] as f64));
    TruthCheck { plant_as_plant: share(0), obstacle_as_plant: share(1), ground_as_plant: share(2), part_as_plant }
}
