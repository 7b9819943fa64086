//! Adding imprinted plant rows never takes plant away from a pixel: the
//! class-sum rule is monotone in plant rows (with or without `min_cos` and
//! `min_margin`). This is why the suite's cross-product check (`--cross`)
//! may run every scenario from the union of all refined heads: whatever
//! one refined head calls plant, the union calls plant too.

use plantnav::frame::SemanticClass;
use plantnav::head::{CosineHead, HeadRow, RowOrigin};
use proptest::prelude::*;

const D: usize = 4;

fn vector() -> impl Strategy<Value = Vec<f32>> {
    prop::collection::vec(-1.0f32..1.0, D).prop_filter("not zero", |v| v.iter().map(|x| x * x).sum::<f32>() > 1e-3)
}

fn imprinted() -> impl Strategy<Value = HeadRow> {
    (vector(), prop::option::of(-0.5f32..0.9), prop::option::of(0.0f32..0.2)).prop_map(|(w, min_cos, min_margin)| {
        HeadRow {
            min_cos,
            min_margin,
            traversability: Some(0.9),
            ..HeadRow::new(SemanticClass::Plant, RowOrigin::Imprinted, w)
        }
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn more_plant_rows_never_take_plant_away(
        base in prop::collection::vec(vector(), 3),
        first in prop::collection::vec(imprinted(), 0..3),
        more in prop::collection::vec(imprinted(), 1..4),
        x in vector(),
    ) {
        let classes = [SemanticClass::Plant, SemanticClass::ArtificialObject, SemanticClass::Ground];
        let rows = base.into_iter().zip(classes).map(|(w, c)| HeadRow::new(c, RowOrigin::Base, w)).collect();
        let mut head = CosineHead::new(D, 16.0, rows).unwrap();
        for r in first {
            head.push_row(r).unwrap();
        }
        let n = x.iter().map(|v| v * v).sum::<f32>().sqrt();
        let x: Vec<f32> = x.iter().map(|v| v / n).collect();
        let before = head.predict(&x);
        let mut union = head.clone();
        for r in more {
            union.push_row(r).unwrap();
        }
        let after = union.predict(&x);
        prop_assert!(after.probs[0] >= before.probs[0] - 1e-5, "{:?} -> {:?}", before.probs, after.probs);
        prop_assert!(!before.is_plant() || after.is_plant());
    }
}

#[test]
fn huge_and_tiny_weights_normalise_and_oversized_heads_are_refused() {
    use plantnav::head::MAX_ROWS;
    // Squares of 1e30 overflow f32: the row must still be a unit vector,
    // not zero (which would make every pixel as likely as any class).
    for scale in [1e30f32, 1e-30] {
        let rows = SemanticClass::ALL
            .iter()
            .enumerate()
            .map(|(i, &c)| {
                let mut w = vec![0.0; 3];
                w[i] = scale;
                HeadRow::new(c, RowOrigin::Base, w)
            })
            .collect();
        let head = CosineHead::new(3, 16.0, rows).unwrap();
        for r in head.rows() {
            let n: f32 = r.weight.iter().map(|v| v * v).sum::<f32>().sqrt();
            assert!((n - 1.0).abs() < 1e-5, "{scale}: norm {n}");
        }
    }
    let many =
        (0..=MAX_ROWS).map(|i| HeadRow::new(SemanticClass::ALL[i % 3], RowOrigin::Base, vec![1.0, 0.0, 0.0])).collect();
    let e = CosineHead::new(3, 16.0, many).unwrap_err();
    assert!(e.to_string().contains("rows"), "{e}");
}
