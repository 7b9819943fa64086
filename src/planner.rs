//! Path availability on the costmap: A* over 8-connected cells, with the
//! per-cell state in flat arrays (as nav2's grid planners keep it).
//!
//! The robot is a point on an inflated costmap (nav2's "footprint by
//! inflation"): a cell with cost ≥ [`INSCRIBED_INFLATED_OBSTACLE`] would put
//! the footprint on an obstacle, so it is impassable; unknown cells are
//! passable at `unknown_cost` when `allow_unknown`. A step of length `ℓ`
//! (metres) into a cell of cost `c` costs `ℓ · (1 + cost_weight · c / 252)`,
//! so passable plants (cost 50 by default) are driven through only when open
//! ground is much longer.
//!
//! One search answers both questions. Impassable cells are allowed at a
//! penalty larger than any passable path, so the cheapest path enters as few
//! of them as possible: when it enters none it is the optimal path; when it
//! must, the lethal cells behind the impassable cells it enters are what
//! blocks the way, and they are reported.

use std::cmp::Reverse;

use radix_heap::RadixHeapMap;

use crate::costmap::{Costmap2D, INSCRIBED_INFLATED_OBSTACLE, LETHAL_OBSTACLE, NO_INFORMATION};

/// What is wrong with a planning request.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PlanError {
    /// A coordinate is NaN or infinite.
    #[error("{which} ({x}, {y}) is not finite")]
    NonFinite {
        /// "start" or "goal".
        which: &'static str,
        /// x, metres.
        x: f64,
        /// y, metres.
        y: f64,
    },
    /// The start or goal lies outside the costmap.
    #[error("{which} ({x}, {y}) is outside the costmap")]
    OutsideMap {
        /// "start" or "goal".
        which: &'static str,
        /// x, metres.
        x: f64,
        /// y, metres.
        y: f64,
    },
    /// A planner setting is out of range.
    #[error("invalid planner configuration: {0}")]
    BadConfig(String),
}

/// Planner settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// Whether unknown cells may be planned through.
    pub allow_unknown: bool,
    /// Cost used for unknown cells when they are allowed (0..=252).
    pub unknown_cost: u8,
    /// Weight of cell cost against distance.
    pub cost_weight: f64,
    /// The robot's inscribed radius, metres: used to name the lethal cells
    /// behind an inscribed cell.
    pub inscribed_radius: f64,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self { allow_unknown: true, unknown_cost: 100, cost_weight: 3.0, inscribed_radius: 0.25 }
    }
}

impl PlannerConfig {
    /// Checks the ranges; [`Planner::plan`] calls this too.
    pub fn validate(&self) -> Result<(), PlanError> {
        if self.unknown_cost > 252 {
            return Err(PlanError::BadConfig(format!("unknown_cost = {} must be <= 252", self.unknown_cost)));
        }
        if !(self.cost_weight.is_finite() && (0.0..=100.0).contains(&self.cost_weight)) {
            return Err(PlanError::BadConfig(format!("cost_weight = {} must be in [0, 100]", self.cost_weight)));
        }
        if !(self.inscribed_radius.is_finite() && self.inscribed_radius >= 0.0) {
            return Err(PlanError::BadConfig(format!(
                "inscribed_radius = {} must be finite and >= 0",
                self.inscribed_radius
            )));
        }
        Ok(())
    }
}

/// A path to the goal.
#[derive(Debug, Clone, PartialEq)]
pub struct Path {
    /// Cells from start to goal.
    pub cells: Vec<(u32, u32)>,
    /// Cell centres, metres.
    pub waypoints: Vec<(f64, f64)>,
    /// Σ ℓ · (1 + cost_weight · c / 252), metres.
    pub cost: f64,
    /// Geometric length, metres.
    pub length: f64,
}

/// Why there is no path.
#[derive(Debug, Clone, PartialEq)]
pub struct Blockage {
    /// Lethal cells (and unknown ones, when unknown is not allowed) that
    /// block the cheapest way, sorted.
    pub blocking_cells: Vec<(u32, u32)>,
    /// Impassable cells the cheapest way would have to enter.
    pub impassable_on_path: Vec<(u32, u32)>,
    /// That cheapest way, start to goal.
    pub relaxed_path: Vec<(u32, u32)>,
}

/// The planner's answer.
#[derive(Debug, Clone, PartialEq)]
pub enum PlanOutcome {
    /// The goal can be reached.
    Path(Path),
    /// It cannot; here is what is in the way.
    Blocked(Blockage),
}

impl PlanOutcome {
    /// Whether a path was found.
    pub fn is_path(&self) -> bool {
        matches!(self, PlanOutcome::Path(_))
    }
}

/// Integer cost units per cell step: the heuristic stays admissible and the
/// search exact.
const STRAIGHT: u64 = 1000;
const DIAGONAL: u64 = 1414;
/// Added for entering an impassable cell. It exceeds every passable path
/// shorter than 2³⁵ / (1414 · (1 + 100)) ≈ 240 000 cells (12 km at 0.05 m),
/// so the search crosses impassable cells only when it must, and a path
/// over at most `MAX_CELLS` cells still sums below `u64::MAX`.
const IMPASSABLE_PENALTY: u64 = 1 << 35;

/// A* over cells `0 .. cells`: the cells from `start` to `goal` and the
/// path's cost, or `None` when the goal cannot be reached.
///
/// The `pathfinding` crate's `astar` keeps each node's cost and parent in a
/// hashed map (~150 ns an expanded cell here); a grid knows its nodes, so
/// they live in flat arrays. The open list is a radix heap: the heuristic
/// is consistent (octile distance under steps that cost at least their
/// length), so the estimates popped never decrease, which is all a radix
/// heap asks, and it pops in about a third of a binary heap's time. Ties
/// go to the entry pushed last (depth first), so the path is optimal and
/// deterministic but not always the one a binary heap would pick.
fn astar_grid<S: IntoIterator<Item = (u64, u64)>>(
    cells: usize,
    start: u64,
    goal: u64,
    mut successors: impl FnMut(&u64) -> S,
    heuristic: impl Fn(&u64) -> u64,
) -> Option<(Vec<u64>, u64)> {
    // Cost so far + 1 (0: never reached), so both arrays start zeroed (the
    // allocator hands out zeroed pages lazily); a parent is read only
    // where a cell was reached.
    let mut reached = vec![0u64; cells];
    let mut parent = vec![0u32; cells];
    // Keyed by the estimate, largest first under `Reverse`.
    let mut open = RadixHeapMap::new();
    reached[start as usize] = 1;
    open.push(Reverse(0u64), (start, 0u64));
    while let Some((Reverse(estimated), (cell, cost))) = open.pop() {
        if cell == goal {
            let mut path = vec![goal];
            let mut at = goal;
            while at != start {
                at = u64::from(parent[at as usize]);
                path.push(at);
            }
            path.reverse();
            return Some((path, cost));
        }
        // A cell is pushed again when a cheaper way to it is found; only
        // its cheapest entry is expanded.
        if cost + 1 > reached[cell as usize] {
            continue;
        }
        for (next, step) in successors(&cell) {
            let new_cost = cost + step;
            let r = &mut reached[next as usize];
            if *r != 0 && *r <= new_cost + 1 {
                continue;
            }
            *r = new_cost + 1;
            parent[next as usize] = cell as u32;
            // Never below the estimate just popped, which a radix heap
            // requires; with a consistent heuristic this changes nothing.
            open.push(Reverse((new_cost + heuristic(&next)).max(estimated)), (next, new_cost));
        }
    }
    None
}

/// Whether the fixed grid (the surveyed structure, inflated) makes cell
/// `(i, j)` impassable: such cells are never entered.
fn fixed_blocks(fixed: Option<&Costmap2D>, i: u32, j: u32) -> bool {
    fixed.is_some_and(|f| f.cost(i, j) >= INSCRIBED_INFLATED_OBSTACLE && f.cost(i, j) != NO_INFORMATION)
}

/// A* path checker over a costmap.
#[derive(Debug, Clone, Default)]
pub struct Planner {
    config: PlannerConfig,
}

impl Planner {
    /// A planner with these settings.
    pub fn new(config: PlannerConfig) -> Self {
        Self { config }
    }

    /// A planner from checked settings.
    pub fn try_new(config: PlannerConfig) -> Result<Self, PlanError> {
        config.validate()?;
        Ok(Self::new(config))
    }

    /// The settings.
    pub fn config(&self) -> &PlannerConfig {
        &self.config
    }

    /// Whether a cell of this cost may be entered, and at what cost.
    fn passable_cost(&self, c: u8) -> Option<u8> {
        match c {
            NO_INFORMATION if self.config.allow_unknown => Some(self.config.unknown_cost),
            c if c >= INSCRIBED_INFLATED_OBSTACLE => None,
            c => Some(c),
        }
    }

    /// Plans from `start` to `goal` (map frame, metres).
    pub fn plan(&self, costmap: &Costmap2D, start: (f64, f64), goal: (f64, f64)) -> Result<PlanOutcome, PlanError> {
        self.plan_with_fixed(costmap, None, start, goal)
    }

    /// Like [`plan`](Self::plan), but cells that are impassable in `fixed`
    /// (same geometry: e.g. the surveyed structure, inflated) are never
    /// entered, not even by the search for blockers, so a blockage is
    /// explained by what perception added, not by walls known to be there.
    pub fn plan_with_fixed(
        &self,
        costmap: &Costmap2D,
        fixed: Option<&Costmap2D>,
        start: (f64, f64),
        goal: (f64, f64),
    ) -> Result<PlanOutcome, PlanError> {
        self.config.validate()?;
        if let Some(f) = fixed
            && f.geometry() != costmap.geometry()
        {
            return Err(PlanError::BadConfig("the fixed grid's geometry differs from the costmap's".into()));
        }
        let hard = |i: u32, j: u32| fixed_blocks(fixed, i, j);
        let g = *costmap.geometry();
        let cell = |which, (x, y): (f64, f64)| {
            if !(x.is_finite() && y.is_finite()) {
                return Err(PlanError::NonFinite { which, x, y });
            }
            g.world_to_cell(x, y).ok_or(PlanError::OutsideMap { which, x, y })
        };
        let s = cell("start", start)?;
        let t = cell("goal", goal)?;
        let (w, h) = (g.width as i64, g.height as i64);
        let pack = |(i, j): (u32, u32)| j as u64 * g.width as u64 + i as u64;
        let unpack = |n: u64| ((n % g.width as u64) as u32, (n / g.width as u64) as u32);
        let weight = self.config.cost_weight / 252.0;
        // Per cell, once: its passable cost (0..=252), or IMPASSABLE, and
        // whether it is fixed structure (HARD, never entered). The search
        // then reads one flat array instead of asking the costmap.
        const IMPASSABLE: u16 = 253;
        const HARD: u16 = 1 << 8;
        let cells_total = g.width as usize * g.height as usize;
        let codes: Vec<u16> = (0..cells_total as u64)
            .map(|n| {
                let (i, j) = unpack(n);
                let c = self.passable_cost(costmap.cost(i, j)).map_or(IMPASSABLE, u16::from);
                if hard(i, j) { c | HARD } else { c }
            })
            .collect();
        // Step costs per code, straight and diagonal.
        let table = |base: u64| -> [u64; 254] {
            let step = |c: usize| (base as f64 * (1.0 + weight * c as f64)).round() as u64;
            std::array::from_fn(|c| if c == IMPASSABLE as usize { IMPASSABLE_PENALTY + step(252) } else { step(c) })
        };
        let (straight_steps, diagonal_steps) = (table(STRAIGHT), table(DIAGONAL));
        let blocked = |i: u32, j: u32| codes[pack((i, j)) as usize] & !HARD == IMPASSABLE;
        let (ti, tj) = (i64::from(t.0), i64::from(t.1));

        let successors = |&n: &u64| {
            let (i, j) = unpack(n);
            let (i, j) = (i64::from(i), i64::from(j));
            let code = |i: i64, j: i64| codes[(j * w + i) as usize];
            // A fixed array, not a Vec: this runs once per expanded cell.
            let mut out = [(0u64, 0u64); 8];
            let mut len = 0;
            for (di, dj) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)] {
                let (ni, nj) = (i + di, j + dj);
                if ni < 0 || nj < 0 || ni >= w || nj >= h {
                    continue;
                }
                let c = code(ni, nj);
                if c & HARD != 0 {
                    continue;
                }
                let diagonal = di != 0 && dj != 0;
                // No cutting corners past impassable cells.
                if diagonal && (code(ni, j) & !HARD == IMPASSABLE || code(i, nj) & !HARD == IMPASSABLE) {
                    continue;
                }
                let steps = if diagonal { &diagonal_steps } else { &straight_steps };
                out[len] = ((nj * w + ni) as u64, steps[c as usize]);
                len += 1;
            }
            out.into_iter().take(len)
        };
        let heuristic = |&n: &u64| {
            let (i, j) = unpack(n);
            let (dx, dy) = ((i64::from(i) - ti).unsigned_abs(), (i64::from(j) - tj).unsigned_abs());
            let (lo, hi) = (dx.min(dy), dx.max(dy));
            STRAIGHT * (hi - lo) + DIAGONAL * lo
        };
        let Some((nodes, total)) = astar_grid(cells_total, pack(s), pack(t), successors, heuristic) else {
            // Only fixed cells can wall the goal off; nothing perception saw is to blame.
            return Ok(PlanOutcome::Blocked(Blockage {
                blocking_cells: Vec::new(),
                impassable_on_path: Vec::new(),
                relaxed_path: Vec::new(),
            }));
        };
        let cells: Vec<(u32, u32)> = nodes.into_iter().map(unpack).collect();

        // The start cell counts too: a robot standing in an obstacle is blocked.
        if cells.iter().all(|&(i, j)| !blocked(i, j)) {
            let waypoints: Vec<_> = cells.iter().map(|&(i, j)| g.cell_centre(i, j)).collect();
            let length = waypoints.windows(2).map(|p| (p[1].0 - p[0].0).hypot(p[1].1 - p[0].1)).sum();
            let cost = total as f64 / STRAIGHT as f64 * g.resolution;
            return Ok(PlanOutcome::Path(Path { cells, waypoints, cost, length }));
        }
        let impassable_on_path: Vec<_> = cells.iter().copied().filter(|&(i, j)| blocked(i, j)).collect();
        let blocking_cells = self.blockers(costmap, &impassable_on_path);
        Ok(PlanOutcome::Blocked(Blockage { blocking_cells, impassable_on_path, relaxed_path: cells }))
    }

    /// Per cell (row-major, as [`Costmap2D::costs`]), whether a path from
    /// `start` can reach it: the cells connected to it through cells the
    /// planner may enter, never through impassable cells of `fixed`. Since
    /// a diagonal step may not cut a corner past an impassable cell, this
    /// is 4-connected reachability. A start outside the map reaches nothing.
    pub fn reachable(&self, costmap: &Costmap2D, fixed: Option<&Costmap2D>, start: (f64, f64)) -> Vec<bool> {
        let g = *costmap.geometry();
        let mut seen = vec![false; g.len()];
        let Some(s) = g.world_to_cell(start.0, start.1) else { return seen };
        let enterable = |i: u32, j: u32| !fixed_blocks(fixed, i, j) && self.passable_cost(costmap.cost(i, j)).is_some();
        seen[g.index(s.0, s.1)] = true;
        let mut stack = vec![s];
        while let Some((i, j)) = stack.pop() {
            let (i, j) = (i64::from(i), i64::from(j));
            for (ni, nj) in [(i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1)] {
                if ni < 0 || nj < 0 || ni >= i64::from(g.width) || nj >= i64::from(g.height) {
                    continue;
                }
                let (ni, nj) = (ni as u32, nj as u32);
                let k = g.index(ni, nj);
                if !seen[k] && enterable(ni, nj) {
                    seen[k] = true;
                    stack.push((ni, nj));
                }
            }
        }
        seen
    }

    /// The lethal (or disallowed unknown) cells that make these cells impassable.
    fn blockers(&self, costmap: &Costmap2D, impassable: &[(u32, u32)]) -> Vec<(u32, u32)> {
        let g = costmap.geometry();
        // Half a cell of slack: inflation measures between cell centres.
        let r = self.config.inscribed_radius + 0.5 * g.resolution;
        let rc = (r / g.resolution).ceil() as i64;
        let mut out = Vec::new();
        for &(i, j) in impassable {
            let c = costmap.cost(i, j);
            if c == LETHAL_OBSTACLE || c == NO_INFORMATION {
                out.push((i, j));
                continue;
            }
            for dj in -rc..=rc {
                for di in -rc..=rc {
                    let (ni, nj) = (i64::from(i) + di, i64::from(j) + dj);
                    if ni < 0 || nj < 0 || ni >= i64::from(g.width) || nj >= i64::from(g.height) {
                        continue;
                    }
                    let d = (di as f64).hypot(dj as f64) * g.resolution;
                    if d <= r && costmap.cost(ni as u32, nj as u32) == LETHAL_OBSTACLE {
                        out.push((ni as u32, nj as u32));
                    }
                }
            }
        }
        out.sort_unstable();
        out.dedup();
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::costmap::{CostmapGeometry, FREE_SPACE};

    proptest::proptest! {
        #[test]
        fn the_flat_search_finds_a_path_as_cheap_as_the_pathfinding_crates(
            w in 1u64..24,
            h in 1u64..24,
            costs in proptest::collection::vec(0u64..12, 576),
            ends in (0u64..576, 0u64..576),
        ) {
            // Cost 0 is a wall; ties are frequent with so few cost levels.
            let n = w * h;
            let (start, goal) = (ends.0 % n, ends.1 % n);
            let successors = |&c: &u64| {
                let (i, j) = ((c % w) as i64, (c / w) as i64);
                let mut out = Vec::new();
                for (di, dj) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)] {
                    let (ni, nj) = (i + di, j + dj);
                    if ni < 0 || nj < 0 || ni >= w as i64 || nj >= h as i64 {
                        continue;
                    }
                    let next = nj as u64 * w + ni as u64;
                    if costs[next as usize] > 0 {
                        let base = if di != 0 && dj != 0 { DIAGONAL } else { STRAIGHT };
                        out.push((next, base * costs[next as usize]));
                    }
                }
                out
            };
            let heuristic = |&c: &u64| {
                let (dx, dy) = ((c % w).abs_diff(goal % w), (c / w).abs_diff(goal / w));
                STRAIGHT * dx.max(dy).abs_diff(dx.min(dy)) + DIAGONAL * dx.min(dy)
            };
            let ours = astar_grid(n as usize, start, goal, successors, heuristic);
            let theirs = pathfinding::directed::astar::astar(&start, successors, heuristic, |&c| c == goal);
            proptest::prop_assert_eq!(ours.as_ref().map(|o| o.1), theirs.map(|t| t.1), "the same optimal cost");
            if let Some((path, cost)) = ours {
                // A real path: start to goal, each step a successor, its
                // steps summing to the cost reported.
                proptest::prop_assert_eq!((path[0], *path.last().unwrap()), (start, goal));
                let mut sum = 0;
                for pair in path.windows(2) {
                    let step = successors(&pair[0]).into_iter().find(|s| s.0 == pair[1]);
                    proptest::prop_assert!(step.is_some(), "{} -> {} is not a step", pair[0], pair[1]);
                    sum += step.unwrap().1;
                }
                proptest::prop_assert_eq!(sum, cost);
            }
        }
    }

    fn grid(w: u32, h: u32) -> Costmap2D {
        Costmap2D::new(CostmapGeometry::new(0.0, 0.0, 0.1, w, h).unwrap(), FREE_SPACE)
    }

    #[test]
    fn open_grid_has_a_straight_path() {
        let m = grid(50, 20);
        let PlanOutcome::Path(p) = Planner::default().plan(&m, (0.05, 1.05), (4.95, 1.05)).unwrap() else {
            panic!("expected a path")
        };
        assert_eq!(p.cells.len(), 50);
        assert!((p.length - 4.9).abs() < 1e-9);
        assert!((p.cost - 4.9).abs() < 1e-6);
    }

    #[test]
    fn a_wall_blocks_and_is_named() {
        let mut m = grid(30, 10);
        for j in 0..10 {
            m.set_cost(15, j, LETHAL_OBSTACLE);
        }
        let PlanOutcome::Blocked(b) = Planner::default().plan(&m, (0.5, 0.5), (2.5, 0.5)).unwrap() else {
            panic!("expected a blockage")
        };
        assert_eq!(b.impassable_on_path.len(), 1);
        assert_eq!(b.blocking_cells.len(), 1);
        assert_eq!(b.blocking_cells[0].0, 15);
    }

    #[test]
    fn reachable_cells_stop_at_walls_and_never_cut_a_corner() {
        // A closed ring of lethal cells around (5, 5), open everywhere else;
        // a diagonal pair of lethal cells at (1, 8) and (2, 9) seals (1, 9).
        let mut m = grid(12, 12);
        for k in 3..=7 {
            for (i, j) in [(k, 3), (k, 7), (3, k), (7, k)] {
                m.set_cost(i, j, LETHAL_OBSTACLE);
            }
        }
        m.set_cost(0, 9, LETHAL_OBSTACLE);
        m.set_cost(1, 8, LETHAL_OBSTACLE);
        m.set_cost(2, 9, LETHAL_OBSTACLE);
        m.set_cost(1, 10, LETHAL_OBSTACLE);
        let g = *m.geometry();
        let planner = Planner::default();
        let r = planner.reachable(&m, None, (0.05, 0.05));
        assert!(r[g.index(11, 11)] && r[g.index(2, 5)]);
        assert!(!r[g.index(5, 5)], "inside the ring");
        assert!(!r[g.index(3, 3)], "the wall itself");
        assert!(!r[g.index(1, 9)], "only diagonals lead in, and they cut corners");
        // The planner agrees: no path into the ring or the sealed cell.
        for to in [(0.55, 0.55), (0.15, 0.95)] {
            assert!(!planner.plan(&m, (0.05, 0.05), to).unwrap().is_path(), "{to:?}");
        }
        // Inside the ring, the ring is all there is; fixed structure walls too.
        assert_eq!(planner.reachable(&m, None, (0.55, 0.55)).iter().filter(|v| **v).count(), 9);
        let mut fixed = grid(12, 12);
        for j in 0..12 {
            fixed.set_cost(9, j, LETHAL_OBSTACLE);
        }
        assert!(!planner.reachable(&m, Some(&fixed), (0.05, 0.05))[g.index(11, 11)]);
        assert!(planner.reachable(&m, None, (-1.0, 0.0)).iter().all(|v| !v));
    }

    #[test]
    fn inscribed_cells_name_the_lethal_cell_behind_them() {
        let mut m = grid(30, 10);
        for j in 0..10 {
            m.set_cost(14, j, INSCRIBED_INFLATED_OBSTACLE);
            m.set_cost(16, j, INSCRIBED_INFLATED_OBSTACLE);
            m.set_cost(15, j, if j == 4 { INSCRIBED_INFLATED_OBSTACLE } else { LETHAL_OBSTACLE });
        }
        let PlanOutcome::Blocked(b) = Planner::default().plan(&m, (0.5, 0.45), (2.5, 0.45)).unwrap() else {
            panic!("expected a blockage")
        };
        assert!(b.blocking_cells.iter().all(|&(i, j)| m.cost(i, j) == LETHAL_OBSTACLE));
        assert!(b.blocking_cells.contains(&(15, 3)) && b.blocking_cells.contains(&(15, 5)));
    }

    #[test]
    fn passable_cost_is_avoided_when_a_detour_is_cheap() {
        // A 5-cell-deep hedge costs 5 · 0.6 extra cells; going round it 6 · 0.414.
        let mut m = grid(30, 10);
        for j in 2..=6 {
            for i in 13..=17 {
                m.set_cost(i, j, 50);
            }
        }
        let PlanOutcome::Path(p) = Planner::default().plan(&m, (0.5, 0.45), (2.5, 0.45)).unwrap() else {
            panic!("expected a path")
        };
        assert!(p.cells.iter().all(|&(i, j)| m.cost(i, j) == FREE_SPACE), "drove through the plant");
    }

    #[test]
    fn fixed_cells_are_never_blamed() {
        // A thin wall of perceived obstacles and a thicker wall that the
        // survey says is there: the blockers named are the perceived ones.
        let mut m = grid(30, 10);
        let mut fixed = grid(30, 10);
        for j in 0..10 {
            m.set_cost(10, j, LETHAL_OBSTACLE);
            for i in 20..23 {
                m.set_cost(i, j, LETHAL_OBSTACLE);
                fixed.set_cost(i, j, LETHAL_OBSTACLE);
            }
        }
        let p = Planner::default();
        let PlanOutcome::Blocked(b) = p.plan_with_fixed(&m, Some(&fixed), (0.5, 0.5), (1.5, 0.5)).unwrap() else {
            panic!()
        };
        assert!(b.blocking_cells.iter().all(|&(i, _)| i == 10), "{:?}", b.blocking_cells);
        // Walled in by fixed cells only: blocked, with nobody to blame.
        let PlanOutcome::Blocked(b) = p.plan_with_fixed(&m, Some(&fixed), (0.5, 0.5), (2.8, 0.5)).unwrap() else {
            panic!()
        };
        assert!(b.blocking_cells.is_empty());
        let other = grid(5, 5);
        assert!(p.plan_with_fixed(&m, Some(&other), (0.5, 0.5), (1.5, 0.5)).is_err());
    }

    #[test]
    fn unknown_can_be_forbidden() {
        let mut m = grid(10, 1);
        m.set_cost(5, 0, NO_INFORMATION);
        assert!(Planner::default().plan(&m, (0.05, 0.05), (0.95, 0.05)).unwrap().is_path());
        let strict = Planner::new(PlannerConfig { allow_unknown: false, ..Default::default() });
        let PlanOutcome::Blocked(b) = strict.plan(&m, (0.05, 0.05), (0.95, 0.05)).unwrap() else { panic!() };
        assert_eq!(b.blocking_cells, vec![(5, 0)]);
    }

    #[test]
    fn bad_requests_are_named() {
        let m = grid(10, 10);
        let p = Planner::default();
        assert!(matches!(p.plan(&m, (f64::NAN, 0.0), (0.5, 0.5)), Err(PlanError::NonFinite { which: "start", .. })));
        assert!(matches!(p.plan(&m, (0.5, 0.5), (5.0, 0.5)), Err(PlanError::OutsideMap { which: "goal", .. })));
        assert!(Planner::try_new(PlannerConfig { cost_weight: -1.0, ..Default::default() }).is_err());
    }
}
