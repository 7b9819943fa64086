//! What moved into the way.
//!
//! A grid planner replans round every lethal cell at once. When a person
//! steps across the robot's lane, that sends the robot on a detour that
//! turns its camera away from them, so the cells they stood in are never
//! seen empty again and stay lethal behind them (issue 14's phantoms).
//! Cells that turn lethal where the map had seen bare floor, with nothing
//! lethal there since, are something that moved in: plants do not. When
//! such cells close the path the robot was on, the navigator holds still
//! and watches them for up to `planner.wait_for_movers_s` before it takes
//! the detour or reports being stuck (nav2's behaviour trees wait the same
//! way for dynamic obstacles). Holding still is always safe; the wait for a
//! set of cells is spent once.

use rustc_hash::{FxHashMap, FxHashSet};

use crate::costmap::{CellBounds, Costmap2D, CostmapGeometry, FREE_SPACE, LETHAL_OBSTACLE};
use crate::planner::Path;

/// Per cell: whether bare floor was seen there with nothing lethal since,
/// and when the cells that moved in turned lethal.
#[derive(Debug, Clone, Default)]
pub(super) struct MoverWatch {
    floor_seen: Vec<bool>,
    moved_in: FxHashMap<(u32, u32), f64>,
}

impl MoverWatch {
    /// Takes in the master costs of the cells in `changed` at `time`.
    pub(super) fn update(&mut self, master: &Costmap2D, changed: &CellBounds, time: f64) {
        let g = master.geometry();
        if self.floor_seen.len() != g.len() {
            self.floor_seen = vec![false; g.len()];
            self.moved_in.clear();
        }
        for (i, j) in changed.clipped(g).cells() {
            let k = g.index(i, j);
            match master.cost(i, j) {
                LETHAL_OBSTACLE => {
                    if std::mem::take(&mut self.floor_seen[k]) {
                        self.moved_in.insert((i, j), time);
                    }
                }
                cost => {
                    self.moved_in.remove(&(i, j));
                    if cost == FREE_SPACE {
                        self.floor_seen[k] = true;
                    }
                }
            }
        }
    }

    /// Whether cell `(i, j)` turned lethal over seen floor at most
    /// `within` seconds before `now`.
    pub(super) fn moved_in_recently(&self, cell: (u32, u32), now: f64, within: f64) -> bool {
        self.moved_in.get(&cell).is_some_and(|&t| now - t <= within)
    }

    /// Cell `(i, j)` holds something rigid the body met: an obstacle that
    /// was hidden, not something that moved in.
    pub(super) fn rigid(&mut self, g: &CostmapGeometry, cell: (u32, u32)) {
        self.moved_in.remove(&cell);
        if let Some(seen) = self.floor_seen.get_mut(g.index(cell.0, cell.1)) {
            *seen = false;
        }
    }

    /// Forgets everything (a new map).
    pub(super) fn clear(&mut self) {
        self.floor_seen.clear();
        self.moved_in.clear();
    }
}

/// The robot holding still for cells that moved into its path.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Hold {
    /// When it began, seconds.
    pub since: f64,
    /// The path the robot was on.
    pub path: Path,
    /// The cells it waits for.
    pub cells: FxHashSet<(u32, u32)>,
}

/// The part of `path` ahead of its waypoint nearest `(x, y)`: that
/// waypoint's index and the length left, metres.
pub(super) fn ahead_of(path: &Path, (x, y): (f64, f64)) -> (usize, f64) {
    let d = |w: &(f64, f64)| (w.0 - x).hypot(w.1 - y);
    let Some(k) = (0..path.waypoints.len()).min_by(|&a, &b| d(&path.waypoints[a]).total_cmp(&d(&path.waypoints[b])))
    else {
        return (0, 0.0);
    };
    let left = path.waypoints[k..].windows(2).map(|w| (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1)).sum();
    (k, left)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::costmap::NO_INFORMATION;

    fn grid() -> Costmap2D {
        Costmap2D::new(CostmapGeometry::new(0.0, 0.0, 0.05, 4, 1).unwrap(), NO_INFORMATION)
    }

    #[test]
    fn only_cells_seen_as_floor_can_move_in() {
        let mut m = grid();
        let all = m.geometry().full_bounds();
        let mut w = MoverWatch::default();
        m.set_cost(0, 0, FREE_SPACE);
        m.set_cost(1, 0, 50);
        w.update(&m, &all, 1.0);
        for i in 0..4 {
            m.set_cost(i, 0, LETHAL_OBSTACLE);
        }
        w.update(&m, &all, 2.0);
        // Floor, then lethal: moved in. A passable plant cell or one never
        // seen turning lethal is the map learning, not a mover.
        assert!(w.moved_in_recently((0, 0), 2.5, 1.0));
        assert!(!w.moved_in_recently((0, 0), 3.5, 1.0), "only recently");
        for i in 1..4 {
            assert!(!w.moved_in_recently((i, 0), 2.5, 1.0), "cell {i}");
        }
        // Lethal again after lethal: not a new mover until floor is seen.
        m.set_cost(0, 0, 100);
        w.update(&m, &all, 3.0);
        m.set_cost(0, 0, LETHAL_OBSTACLE);
        w.update(&m, &all, 3.1);
        assert!(!w.moved_in_recently((0, 0), 3.2, 1.0));
    }

    #[test]
    fn a_cell_the_body_met_something_rigid_in_has_not_moved_in() {
        let mut m = grid();
        let all = m.geometry().full_bounds();
        let mut w = MoverWatch::default();
        m.set_cost(0, 0, FREE_SPACE);
        m.set_cost(1, 0, FREE_SPACE);
        w.update(&m, &all, 1.0);
        m.set_cost(0, 0, LETHAL_OBSTACLE);
        m.set_cost(1, 0, LETHAL_OBSTACLE);
        w.update(&m, &all, 2.0);
        w.rigid(m.geometry(), (0, 0));
        assert!(!w.moved_in_recently((0, 0), 2.1, 1.0), "a contact is an obstacle");
        assert!(w.moved_in_recently((1, 0), 2.1, 1.0));
        // Nor does it move in later without floor seen again.
        m.set_cost(0, 0, 100);
        w.update(&m, &all, 3.0);
        m.set_cost(0, 0, LETHAL_OBSTACLE);
        w.update(&m, &all, 3.1);
        assert!(!w.moved_in_recently((0, 0), 3.2, 1.0));
        w.rigid(m.geometry(), (9, 9));
    }

    #[test]
    fn the_length_left_counts_from_the_nearest_waypoint() {
        let path = Path {
            cells: vec![(0, 0); 3],
            waypoints: vec![(0.0, 0.0), (1.0, 0.0), (1.0, 2.0)],
            cost: 0.0,
            length: 3.0,
        };
        assert_eq!(ahead_of(&path, (0.9, 0.1)), (1, 2.0));
        assert_eq!(ahead_of(&path, (-5.0, 0.0)), (0, 3.0));
    }
}
