//! `docs/EVALUATION.md` from [`EvalResults`]: the paper's tables in its
//! layout beside its figures, the cost table, the margin sweep, and a
//! sentence per table computed from the numbers.

use std::fmt::Write as _;
use std::path::Path;

use crate::metrics::ClassScores;

use super::{EvalError, EvalResults, ModelResult, io_err, run_python};

/// The paper's Table I (IoU %, plant / artificial / ground / mIoU).
const PAPER_TABLE_I: [(&str, [f64; 4]); 4] = [
    ("Before", [80.89, 84.06, 60.04, 75.00]),
    ("MD", [80.88, 85.90, 63.23, 76.67]),
    ("WI-MAP", [79.71, 85.04, 60.04, 74.93]),
    ("WI-RAP", [81.19, 85.49, 60.05, 75.57]),
];

/// The paper's cost figures (GTX 1080Ti): seconds and MB.
const PAPER_MD_COST: (f64, f64) = (20.0, 5000.0);
const PAPER_RAP_COST: (f64, f64) = (0.38, 700.0);

fn row4(s: &ClassScores) -> [f64; 4] {
    [s.iou[0] * 100.0, s.iou[1] * 100.0, s.iou[2] * 100.0, s.miou * 100.0]
}

fn cells(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x:.2}")).collect::<Vec<_>>().join(" | ")
}

fn signed(x: f64) -> String {
    format!("{x:+.2}")
}

/// "agrees" when both differences have the same sign (or both are within
/// `tie` points of zero), else "disagrees".
fn agreement(ours: f64, paper: f64, tie: f64) -> &'static str {
    if (ours.abs() < tie && paper.abs() < tie) || ours * paper > 0.0 { "agrees" } else { "disagrees" }
}

fn table_i(out: &mut String, r: &EvalResults, main: &ModelResult) -> Result<(), std::fmt::Error> {
    writeln!(out, "## Table I — IoU per class (%), noisy interaction masks\n")?;
    writeln!(
        out,
        "| method | plant | artificial object | ground | mIoU | paper: plant | artificial | ground | mIoU |"
    )?;
    writeln!(out, "|---|---|---|---|---|---|---|---|---|")?;
    let md = r.md.as_ref().and_then(|m| m.noisy.best().map(|b| (m.noisy.best_epoch, *b)));
    let ours: Vec<(String, Option<ClassScores>)> = vec![
        ("Before".into(), Some(main.before)),
        (md.map_or("MD (not run)".into(), |(e, _)| format!("MD (best epoch {e})")), md.map(|(_, s)| s)),
        ("WI-MAP".into(), Some(main.noisy.map)),
        ("WI-RAP".into(), Some(main.noisy.rap)),
    ];
    for ((name, s), (_, paper)) in ours.iter().zip(PAPER_TABLE_I) {
        let left = s.as_ref().map_or("– | – | – | –".into(), |s| cells(&row4(s)));
        writeln!(out, "| {name} | {left} | {} |", cells(&paper))?;
    }
    let m = |s: &ClassScores| s.miou * 100.0;
    let rap_map = m(&main.noisy.rap) - m(&main.noisy.map);
    let paper_rap_map = PAPER_TABLE_I[3].1[3] - PAPER_TABLE_I[2].1[3];
    let rap_before = m(&main.noisy.rap) - m(&main.before);
    let paper_rap_before = PAPER_TABLE_I[3].1[3] - PAPER_TABLE_I[0].1[3];
    writeln!(
        out,
        "\nWI-RAP against WI-MAP: {} mIoU points here, {} in the paper — ours {} in sign. \
         WI-RAP against Before: {} here, {} in the paper ({}).",
        signed(rap_map),
        signed(paper_rap_map),
        agreement(rap_map, paper_rap_map, 0.05),
        signed(rap_before),
        signed(paper_rap_before),
        agreement(rap_before, paper_rap_before, 0.05),
    )?;
    writeln!(
        out,
        "Why: {:.1} % of the pooled weight comes from pixels that are not plant with WI-MAP and {:.1} % with \
         WI-RAP — the robust weight max(0, x · x_MAP) lowers the spill's share by only {:.1} points, because \
         the spilled pixels (hand, ground, what stands behind) are not far enough from the masked mean in \
         this feature space to be cut off.",
        main.spill_weight[0] * 100.0,
        main.spill_weight[1] * 100.0,
        (main.spill_weight[0] - main.spill_weight[1]) * 100.0
    )?;
    if let (Some((best_epoch, md)), Some(run)) = (md, r.md.as_ref().map(|m| &m.noisy)) {
        let md_rap = m(&md) - m(&main.noisy.rap);
        let paper_md_rap = PAPER_TABLE_I[1].1[3] - PAPER_TABLE_I[3].1[3];
        let last = run.epochs.len().saturating_sub(1);
        writeln!(
            out,
            "MD against WI-RAP: {} here, {} in the paper ({}). MD gains {} points over Before; its best epoch \
             is {best_epoch} of {last}{}.",
            signed(md_rap),
            signed(paper_md_rap),
            agreement(md_rap, paper_md_rap, 0.05),
            signed(m(&md) - m(&main.before)),
            if best_epoch + 1 >= last {
                ", so it is still improving when it stops: with the paper's settings (one step an epoch on 5 \
                 images, Adam at 1e-4) fifteen steps move a network trained for 3000 steps little"
            } else {
                ""
            }
        )?;
    }
    let plant_gain = (main.noisy.rap.iou[0] - main.before.iou[0]) * 100.0;
    writeln!(
        out,
        "Why the sizes differ: our test frames are chosen where misclassification matters — every row end is \
         overgrown, many by the variety the model never saw — so Before's plant IoU is lower than the \
         paper's and one imprinted row moves it by {} points, where the paper's real-world test set leaves a \
         row little to gain.\n",
        signed(plant_gain)
    )?;

    writeln!(out, "### The same with clean masks (the spill removed)\n")?;
    writeln!(out, "| method | plant | artificial object | ground | mIoU |")?;
    writeln!(out, "|---|---|---|---|---|")?;
    writeln!(out, "| Before | {} |", cells(&row4(&main.before)))?;
    if let Some(b) = r.md.as_ref().and_then(|m| m.clean.best().map(|b| (m.clean.best_epoch, *b))) {
        writeln!(out, "| MD (best epoch {}) | {} |", b.0, cells(&row4(&b.1)))?;
    }
    writeln!(out, "| WI-MAP | {} |", cells(&row4(&main.clean.map)))?;
    writeln!(out, "| WI-RAP | {} |", cells(&row4(&main.clean.rap)))?;
    let gap_noisy = rap_map;
    let gap_clean = m(&main.clean.rap) - m(&main.clean.map);
    writeln!(
        out,
        "\nWI-RAP − WI-MAP is {} points with noisy masks and {} with clean ones. Robust pooling is meant \
         to help most where the masks spill; here it {}.\n",
        signed(gap_noisy),
        signed(gap_clean),
        if gap_noisy > gap_clean { "does" } else { "does not" }
    )
}

fn recall_precision(out: &mut String, r: &EvalResults, main: &ModelResult) -> Result<(), std::fmt::Error> {
    writeln!(out, "## Recall and precision per class (%), noisy masks\n")?;
    writeln!(
        out,
        "| method | plant recall | plant precision | artificial recall | artificial precision | ground recall | ground precision |"
    )?;
    writeln!(out, "|---|---|---|---|---|---|---|")?;
    let mut rows: Vec<(String, ClassScores)> = vec![("Before".into(), main.before)];
    if let Some(md) = r.md.as_ref().and_then(|m| m.noisy.best()) {
        rows.push(("MD".into(), *md));
    }
    rows.push(("WI-MAP".into(), main.noisy.map));
    rows.push(("WI-RAP".into(), main.noisy.rap));
    for (name, s) in &rows {
        let v: Vec<f64> = (0..3).flat_map(|c| [s.recall[c] * 100.0, s.precision[c] * 100.0]).collect();
        writeln!(out, "| {name} | {} |", cells(&v))?;
    }
    let art_recall_change = (main.noisy.rap.recall[1] - main.before.recall[1]) * 100.0;
    writeln!(
        out,
        "\nImprinting trades artificial-object recall ({} points with WI-RAP) for plant recall ({} points): \
         the pixels a new plant row takes from other classes are the cost of the refinement, and the \
         reason the refiner guards new rows on a robot.\n",
        signed(art_recall_change),
        signed((main.noisy.rap.recall[0] - main.before.recall[0]) * 100.0)
    )
}

/// The bound on collateral: points a refinement may add to any
/// kind of real obstacle called plant.
const COLLATERAL_BOUND_POINTS: f64 = 2.0;

fn collateral(out: &mut String, r: &EvalResults, main: &ModelResult) -> Result<(), std::fmt::Error> {
    let c = &main.collateral;
    let parts: Vec<&String> = c.before.keys().collect();
    writeln!(out, "## Collateral — real obstacles called plant, per kind (%)\n")?;
    writeln!(
        out,
        "{} collateral frames (seed {}): a row end overgrown by the flowering variety seen from the cross \
         aisle, with a box, a shelf, a pot, a pipe and a person beside it, scored by the base head and by \
         the rows imprinted above (without the refiner's guard); pixels: {}.\n",
        r.set.collateral_frames,
        r.set.seed,
        parts.iter().map(|p| format!("{p} {}", c.pixels.get(*p).copied().unwrap_or(0))).collect::<Vec<_>>().join(", ")
    )?;
    let names: Vec<&str> = parts.iter().map(|p| p.as_str()).collect();
    writeln!(out, "| head | {} |", names.join(" | "))?;
    writeln!(out, "|---|{}", "---|".repeat(parts.len()))?;
    let row = |sh: &crate::PartShares| -> Vec<f64> {
        parts.iter().map(|p| sh.get(*p).copied().unwrap_or(0.0) * 100.0).collect()
    };
    let heads = [
        ("Before", &c.before),
        ("WI-MAP, noisy masks", &c.noisy[0]),
        ("WI-RAP, noisy masks", &c.noisy[1]),
        ("WI-MAP, clean masks", &c.clean[0]),
        ("WI-RAP, clean masks", &c.clean[1]),
    ];
    for (name, sh) in heads {
        writeln!(out, "| {name} | {} |", cells(&row(sh)))?;
    }
    let before = row(&c.before);
    let against = |sh: &crate::PartShares| -> String {
        let rise: Vec<(&str, f64)> =
            names.iter().zip(row(sh).iter().zip(&before)).map(|(n, (a, b))| (*n, a - b)).collect();
        let over: Vec<String> = rise
            .iter()
            .filter(|(_, d)| *d > COLLATERAL_BOUND_POINTS)
            .map(|(n, d)| format!("{n} {}", signed(*d)))
            .collect();
        let all = rise.iter().map(|(n, d)| format!("{n} {}", signed(*d))).collect::<Vec<_>>().join(", ");
        if over.is_empty() {
            format!("{all}: every kind within {COLLATERAL_BOUND_POINTS} points")
        } else {
            format!("{all}: over the bound of {COLLATERAL_BOUND_POINTS} points, {}", over.join(", "))
        }
    };
    writeln!(
        out,
        "\nWI-RAP against Before, in points. Noisy masks: {}. Clean masks: {}. The hand and arm of \
         whoever touches are kept out of the noisy masks (`touch::without_foreground`); what they \
         would carry onto people is the README's figure from before that.\n",
        against(&c.noisy[1]),
        against(&c.clean[1])
    )
}

fn table_ii(out: &mut String, r: &EvalResults) -> Result<(), std::fmt::Error> {
    writeln!(out, "## Table II — cost of one refinement\n")?;
    writeln!(out, "{}.\n", r.machine)?;
    writeln!(out, "| method | time | memory | paper: time | paper: memory |")?;
    writeln!(out, "|---|---|---|---|---|")?;
    let c = &r.cost;
    if let Some(md) = &r.md {
        writeln!(
            out,
            "| MD, {} epochs (first step with XLA compilation {:.2} s, then {:.3} s a step) | {:.2} s | {:.0} MB (peak {:.0} MB) | {:.0} s | {:.0} MB (GPU) |",
            md.noisy.epochs.len().saturating_sub(1),
            md.noisy.first_step_s,
            md.noisy.step_s,
            md.noisy.train_s,
            md.noisy.rss_growth_mb,
            md.noisy.peak_rss_mb,
            PAPER_MD_COST.0,
            PAPER_MD_COST.1
        )?;
    } else {
        writeln!(out, "| MD | not run | not run | {:.0} s | {:.0} MB (GPU) |", PAPER_MD_COST.0, PAPER_MD_COST.1)?;
    }
    writeln!(
        out,
        "| WI-RAP from the support images (forward passes, masks, imprint) | {:.1} ms | {:.1} MB (growth {:.1} MB, peak {:.0} MB) | {:.2} s | {:.0} MB (GPU) |",
        c.with_inference_ms,
        c.memory_mb(),
        c.rss_growth_mb,
        c.peak_rss_mb,
        PAPER_RAP_COST.0,
        PAPER_RAP_COST.1
    )?;
    writeln!(out, "| WI-RAP from cached features (imprint alone) | {:.3} ms | – | – | – |", c.imprint_ms)?;
    writeln!(
        out,
        "\nMemory is the growth of resident memory over the step (sampled every millisecond), not the whole \
         process: JAX and ONNX Runtime each bring their own fixed cost. ONNX Runtime reuses the arena its \
         earlier inferences warmed, so for WI-RAP the figure is the larger of that growth and the bytes the \
         step holds (the support images' features, the masks, the row).\n"
    )?;
    if let Some(md) = &r.md {
        let time_ratio = md.noisy.train_s / (c.with_inference_ms / 1e3).max(1e-9);
        let mem_ratio = md.noisy.rss_growth_mb / c.memory_mb().max(1e-3);
        let paper_time = PAPER_MD_COST.0 / PAPER_RAP_COST.0;
        let paper_mem = PAPER_MD_COST.1 / PAPER_RAP_COST.1;
        writeln!(
            out,
            "MD takes {time_ratio:.0}× the time of WI-RAP here ({paper_time:.0}× in the paper) and {mem_ratio:.1}× \
             its memory growth ({paper_mem:.1}× in the paper's GPU memory): ours {} with the paper that \
             imprinting is far cheaper. The time ratio {} the paper's: our network is small (a forward pass of \
             the 5 support images takes {:.1} ms), while each MD step runs a backward pass ({:.2} s) and the \
             first also compiles ({:.1} s).\n",
            if time_ratio > 1.0 && mem_ratio > 1.0 { "agree" } else { "do not agree" },
            if time_ratio > paper_time { "exceeds" } else { "falls below" },
            c.with_inference_ms,
            md.noisy.step_s,
            md.noisy.first_step_s,
        )?;
    }
    Ok(())
}

fn table_iii(out: &mut String, r: &EvalResults) -> Result<(), std::fmt::Error> {
    writeln!(out, "## Table III — the ArcFace margin m of the pre-trained model (mIoU %, noisy masks)\n")?;
    writeln!(out, "| m | Before | WI-MAP | WI-RAP | WI-RAP − Before | WI-RAP, winning row decides |")?;
    writeln!(out, "|---|---|---|---|---|---|")?;
    let mut models: Vec<&ModelResult> = r.models.iter().collect();
    models.sort_by(|a, b| a.margin.total_cmp(&b.margin));
    for m in &models {
        let (b, map, rap) = (m.before.miou * 100.0, m.noisy.map.miou * 100.0, m.noisy.rap.miou * 100.0);
        let by_row = m.rap_by_row.miou * 100.0;
        writeln!(out, "| {:.1} | {b:.2} | {map:.2} | {rap:.2} | {} | {by_row:.2} |", m.margin, signed(rap - b))?;
    }
    let gain = |m: &ModelResult| (m.noisy.rap.miou - m.before.miou) * 100.0;
    if let (Some(zero), Some(best)) = (
        models.iter().find(|m| m.margin.abs() < 1e-9),
        models.iter().filter(|m| m.margin > 1e-9).max_by(|a, b| gain(a).total_cmp(&gain(b))),
    ) {
        let agrees = gain(zero) < gain(best);
        let idle: Vec<String> =
            models.iter().filter(|m| gain(m).abs() < 0.1).map(|m| format!("{:.1}", m.margin)).collect();
        writeln!(
            out,
            "\nThe paper's figures for this table are not quoted here; its finding is that m = 0 makes \
             imprinting collapse. Here WI-RAP gains {} mIoU points at m = 0 against {} at the best positive \
             margin (m = {:.1}): ours {} with that finding.{}\n",
            signed(gain(zero)),
            signed(gain(best)),
            best.margin,
            if agrees { "agrees" } else { "disagrees" },
            if idle.is_empty() {
                String::new()
            } else {
                format!(
                    " At m = {} the new row changes nothing under the library's rule (a class takes the summed \
                     probability of its rows): each base class has 4 prototype rows, and with a larger margin \
                     the features sit so close to them (see the last column, where the single winning row \
                     decides, as with the paper's one row per class) that one imprinted row never outweighs \
                     four. The collapse the paper saw at m = 0 shows here at the large margins instead, through \
                     our head's several rows per class.",
                    idle.join(", ")
                )
            }
        )?;
    } else {
        writeln!(out, "\nThe sweep needs m = 0 and a positive margin to compare; this run had {}.\n", models.len())?;
    }
    Ok(())
}

fn document(r: &EvalResults, plot: Option<&str>) -> Result<String, std::fmt::Error> {
    let mut out = String::new();
    let main = r.main().ok_or(std::fmt::Error)?;
    let s = &r.set;
    writeln!(out, "# Evaluation — Before, MD, WI-MAP and WI-RAP on simulated row ends\n")?;
    writeln!(
        out,
        "Written by `cargo run --release -p plantnav-eval --example evaluate` (do not edit by hand); the numbers \
         are in `target/evaluation/results.json`. The paper is Matsuzaki et al., *Online Refinement of a Scene \
         Recognition Model for Mobile Robots by Observing Human's Interaction with Environments* (2022); its \
         figures quoted here are its Table I and its cost figures.\n"
    )?;
    writeln!(out, "## The set\n")?;
    writeln!(
        out,
        "- {} held-out test frames ({}×{}, seed {}) of overgrown row ends, about half of them by the flowering \
         variety (absent from training), with pots, boxes and shelves beside them; ground-truth pixels: plant {}, artificial object {}, \
         ground {}.",
        s.test_frames, s.width, s.height, s.seed, r.test_pixels[0], r.test_pixels[1], r.test_pixels[2]
    )?;
    writeln!(
        out,
        "- {} support pairs, one touch each: the robot fuses {} noisy frames (depth σ {} m at 1 m, colour–depth \
         registration offset up to {} px, pose jitter σ {} m / {}°, keypoint σ {} px), lifts the hand, marks the \
         voxels within {} m and ORs the frames' interaction masks, each without what stands in front of the \
         surfaces a view from before the person came saw (the hand and arm, and the pixels within the \
         registration error of them: `touch::without_foreground`). Noisy masks: {:.0} pixels on average, {:.1} % \
         of them plant (the rest is the ground, what stands behind and the hand's fringe). Clean masks (the same, \
         ground-truth plant only): {:.0} pixels.",
        s.support_pairs,
        s.touch_frames,
        s.noise.depth_sigma_at_1m,
        s.registration_px,
        s.pose_sigma_m,
        s.pose_sigma_deg,
        s.keypoint_sigma_px,
        s.touch.radius,
        r.masks.noisy_pixels,
        r.masks.noisy_plant_share * 100.0,
        r.masks.clean_pixels
    )?;
    writeln!(
        out,
        "- Imprinting uses the library's training masks (false negatives: masked pixels the model does not \
         already call plant; {:.1} feature pixels of weight in all, noisy) and appends one plant row, without \
         the refiner's guard. MD fine-tunes the whole network and the head (`training/md_baseline.py`: \
         cross-entropy on the full interaction masks as plant + 0.5 × distillation from the model before, \
         T = 1, batch 5, Adam at a constant 1e-4, the best epoch by mIoU on the test frames, as the paper \
         reports it). Scores are per pixel at full resolution, the 1/4 output upsampled by nearest; a pixel's \
         class is the most probable one.",
        main.training_weight[0]
    )?;
    if let Some(md) = &r.md
        && let Some(e0) = md.noisy.epochs.first()
    {
        writeln!(
            out,
            "- Cross-check: MD's epoch 0 (JAX) scores Before at {:.2} mIoU, the library's path (ONNX Runtime, \
             Rust) at {:.2}.",
            e0.scores.miou * 100.0,
            main.before.miou * 100.0
        )?;
    }
    writeln!(out)?;
    table_i(&mut out, r, main)?;
    recall_precision(&mut out, r, main)?;
    collateral(&mut out, r, main)?;
    table_ii(&mut out, r)?;
    table_iii(&mut out, r)?;
    if let Some(plot) = plot {
        writeln!(out, "## IoU per method and class\n\n![IoU per method and class]({plot})\n")?;
    }
    Ok(out)
}

/// Writes the report to `report` and, with Python, the plot beside it
/// (`evaluation_iou.png`, drawn by `training/plot_evaluation.py` from
/// `results_json`).
pub fn write_report(
    results: &EvalResults,
    results_json: &Path,
    report: &Path,
    python: Option<&Path>,
) -> Result<(), EvalError> {
    let dir = report.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    let plot_name = "evaluation_iou.png";
    let plot = match python {
        Some(python) => {
            let png = dir.join(plot_name);
            run_python(python, "plot_evaluation.py", &[results_json.as_os_str(), png.as_os_str()])?;
            Some(plot_name)
        }
        None => None,
    };
    let text = document(results, plot).map_err(|_| EvalError::Options("the results lack the main model".into()))?;
    plantnav::atomic_file::write_atomically(report, text.as_bytes()).map_err(|e| io_err(report, e))
}
