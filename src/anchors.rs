//! Where an imprinted row may speak: within `radius` of the voxels whose
//! touch taught it, in this map.
//!
//! A row imprinted from a touch generalises by feature similarity alone,
//! and the shipped features put boxes and people close to an unfamiliar
//! plant: a row that calls the whole overgrowth plant may call a person
//! across the house plant too. The touch vouches only for what is near it,
//! so a row takes part in a pixel's prediction only where the pixel's
//! surface point lies within `radius` of the row's anchors (the centres of
//! the voxels the hand touched). Everywhere else the base head decides, as
//! if the row did not exist. Rows a head brought with it (loaded from a
//! file, made in another map or session) have no anchors here, so they
//! make nothing passable until a touch in this map teaches again; they stay
//! in the head, are saved with it, and can be undone. An infinite radius
//! turns anchoring off: every row speaks everywhere.

use nalgebra::Point3;

use crate::frame::SemanticImage;
use crate::head::{CosineHead, HeadError};
use crate::keyframes::Keyframe;
use crate::surface::{block_centre, block_depths};

/// Anchors are thinned to one point per cube of this edge (metres): a
/// touch marks tens of voxels within 5 cm of the hand, and a few points
/// describe where it was as well.
const THIN_M: f64 = 0.1;

/// Per head row, the points its touch vouched for.
#[derive(Debug, Clone, PartialEq)]
pub struct RowAnchors {
    radius: f64,
    rows: Vec<Vec<Point3<f64>>>,
}

impl RowAnchors {
    /// No row anchored yet.
    pub fn new(radius: f64) -> Self {
        Self { radius, rows: Vec::new() }
    }

    /// The radius rows speak within, metres.
    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// Anchors row `row` at `points` (keeps what it had).
    pub fn anchor(&mut self, row: usize, points: impl IntoIterator<Item = Point3<f64>>) {
        if self.rows.len() <= row {
            self.rows.resize(row + 1, Vec::new());
        }
        let cell = |p: &Point3<f64>| (p.coords / THIN_M).map(f64::floor);
        for p in points {
            if !self.rows[row].iter().any(|q| cell(q) == cell(&p)) {
                self.rows[row].push(p);
            }
        }
    }

    /// Forgets the anchors of rows at index `rows` and above (after an undo).
    pub fn truncate(&mut self, rows: usize) {
        self.rows.truncate(rows);
    }

    /// The anchors of `row`.
    pub fn of(&self, row: usize) -> &[Point3<f64>] {
        self.rows.get(row).map_or(&[], Vec::as_slice)
    }

    /// Whether anchoring is off (an infinite radius): every row speaks
    /// everywhere, loaded ones too.
    pub fn off(&self) -> bool {
        self.radius == f64::INFINITY
    }

    /// Whether `row` speaks at `p`.
    pub fn speaks_at(&self, row: usize, p: &Point3<f64>) -> bool {
        if self.off() {
            return true;
        }
        let r2 = self.radius * self.radius;
        self.of(row).iter().any(|a| (a - p).norm_squared() <= r2)
    }

    /// Whether any row has an anchor.
    pub fn any(&self) -> bool {
        self.rows.iter().any(|r| !r.is_empty())
    }

    /// Per feature pixel of `k`, the map point of its surface: its block's
    /// centre ray at the block's median valid depth; `None` where the block
    /// has no return.
    pub fn surface_points(k: &Keyframe) -> Vec<Option<Point3<f64>>> {
        let fw = k.output.features.width();
        let stride = (k.depth.width() / fw).max(1);
        block_depths(k)
            .into_iter()
            .enumerate()
            .map(|(i, z)| {
                let (c, r) = (i as u32 % fw, i as u32 / fw);
                let (u, v) = block_centre(c, r, stride);
                z.map(|z| k.t_map_camera * k.intrinsics.back_project(u, v, z))
            })
            .collect()
    }

    /// Which imprinted rows speak at each feature pixel of `k`, as
    /// [`CosineHead::semantic_image_where`] takes it.
    pub fn speaker(&self, k: &Keyframe) -> impl Fn(usize, usize) -> bool + '_ {
        let points = if self.any() && !self.off() { Self::surface_points(k) } else { Vec::new() };
        move |i, row| self.off() || points.get(i).copied().flatten().is_some_and(|p| self.speaks_at(row, &p))
    }

    /// The semantic image of `k` under `head`, each imprinted row speaking
    /// only near its anchors.
    pub fn semantic_image(&self, head: &CosineHead, k: &Keyframe) -> Result<SemanticImage, HeadError> {
        head.semantic_image_where(&k.output, self.speaker(k))
    }

    /// The winning row per feature pixel of `k`, rows speaking as in
    /// [`semantic_image`](Self::semantic_image).
    pub fn winning_rows(&self, head: &CosineHead, k: &Keyframe) -> Result<Vec<u16>, HeadError> {
        head.winning_rows_where(&k.output, self.speaker(k))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn anchors_are_thinned_and_speak_within_the_radius() {
        let mut a = RowAnchors::new(1.0);
        a.anchor(4, [Point3::new(0.0, 0.0, 0.5), Point3::new(0.01, 0.02, 0.51), Point3::new(0.3, 0.0, 0.5)]);
        assert_eq!(a.of(4).len(), 2, "points within one 0.1 m cube count once");
        assert!(a.speaks_at(4, &Point3::new(1.2, 0.0, 0.5)));
        assert!(!a.speaks_at(4, &Point3::new(1.4, 0.0, 0.5)));
        assert!(!a.speaks_at(3, &Point3::new(0.0, 0.0, 0.5)), "a row without anchors never speaks");
        a.truncate(4);
        assert!(!a.any());
        assert!(RowAnchors::new(f64::INFINITY).speaks_at(3, &Point3::origin()), "an infinite radius is off");
    }
}
