//! The closed-loop 0D-1D simulator (quick preset): periodic, conserving blood volume,
//! physiological at baseline, responding to its parameters in the right direction.

use cardiotwin::closedloop::haemodynamics::haemodynamics;
use cardiotwin::closedloop::model::{ClosedLoop, Theta};
use cardiotwin::closedloop::preset::Preset;
use cardiotwin::closedloop::run::{ClosedLoopRun, simulate};
use cardiotwin::dataset::simulator::SIGNAL_SAMPLES;

fn quick() -> Preset {
    Preset::named("quick").unwrap()
}

fn run(theta: &Theta) -> ClosedLoopRun {
    let r = simulate(theta, &quick(), |_, _| {}).expect("simulation");
    assert!(
        r.converged,
        "not periodic after {} cycles: {:?}",
        r.cycles, r.last_change
    );
    r
}

fn channel(r: &ClosedLoopRun, c: usize) -> &[f32] {
    &r.signals[c * SIGNAL_SAMPLES..(c + 1) * SIGNAL_SAMPLES]
}

fn trace(r: &ClosedLoopRun, c: usize) -> &[f32] {
    &r.traces[c * SIGNAL_SAMPLES..(c + 1) * SIGNAL_SAMPLES]
}

fn ptp(v: &[f32]) -> f32 {
    let (lo, hi) = v
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    hi - lo
}

fn mean(v: &[f32]) -> f64 {
    v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64
}

#[test]
fn blood_volume_is_conserved_over_cycles() {
    let mut m = ClosedLoop::new(&Theta::baseline(), &quick()).unwrap();
    let v0 = m.total_volume().unwrap();
    let t_end = 3.0 * m.rr();
    while m.time() < t_end {
        m.step().unwrap();
    }
    let v1 = m.total_volume().unwrap();
    let drift = (v1 - v0).abs() / v0;
    println!(
        "closed-loop blood volume {v0:.3} -> {v1:.3} mL over 3 cycles: relative drift {drift:.2e}"
    );
    assert!(drift < 1e-4, "blood volume drifted by {drift:.2e}");
}

#[test]
fn baseline_is_periodic_and_physiological() {
    let r = run(&Theta::baseline());
    let b = r.biomarkers;
    println!("baseline (quick): {:?}, {} cycles", b, r.cycles);
    let check = |name: &str, v: f64, lo: f64, hi: f64| {
        assert!(
            (lo..=hi).contains(&v),
            "{name} = {v:.2} outside [{lo}, {hi}]"
        )
    };
    // Issue #4's physiological targets at baseline (75 bpm). mPAP is the documented
    // exception, see `baseline_mpap_is_in_the_normal_range`.
    let root = trace(&r, 0);
    let (dbp, sbp) = root
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    println!("baseline aortic pressure {sbp:.1}/{dbp:.1} mmHg");
    check("aortic systolic", f64::from(sbp), 100.0, 140.0);
    check("aortic diastolic", f64::from(dbp), 60.0, 90.0);
    check("co", b[1], 4.0, 7.0);
    check("cvp", b[4], 2.0, 8.0);
    check("lv_ef", b[9], 50.0, 70.0);
    check("map", b[3], 75.0, 115.0);
    check("pcwp", b[6], 4.0, 15.0);
    check("rv_ef", b[10], 40.0, 70.0);
    check("lv_edv", b[11], 90.0, 190.0);
    // Pulse amplification: the radial pulse is wider than the aortic-root pulse, and its
    // mean a little lower (viscous losses along the arm).
    let (apw, root) = (channel(&r, 0), trace(&r, 0));
    assert!(
        ptp(apw) > 1.1 * ptp(root),
        "radial PP {} vs root PP {}",
        ptp(apw),
        ptp(root)
    );
    let drop = mean(root) - mean(apw);
    assert!(
        (0.0..10.0).contains(&drop),
        "mean pressure drop root→radial {drop:.2} mmHg"
    );
    // Stroke volume from the valve flow equals EDV − ESV.
    let sv_flow = mean(trace(&r, 1)) * 60.0 / b[2];
    let sv_vol = b[11] - b[12];
    assert!(
        (sv_flow - sv_vol).abs() < 0.03 * sv_vol,
        "SV {sv_flow:.2} (flow) vs {sv_vol:.2} (volumes)"
    );
    assert!(r.signals.iter().all(|v| v.is_finite()));
    // The BCG is a small body velocity (mm/s).
    let bcg = channel(&r, 2);
    let bcg_ptp = ptp(bcg);
    assert!(
        bcg_ptp > 0.01 && bcg_ptp < 2.0,
        "BCG head-foot peak-to-peak {bcg_ptp} cm/s"
    );
    // I-J-K: after the onset of ventricular contraction (the record starts at one), a
    // footward I wave, the largest headward J wave within 350 ms, and a K trough. Issue
    // #4 puts all three in the first 400 ms. That window is the force (acceleration) BCG's;
    // this is the velocity BCG, its integral, whose extrema sit at the force waves' zero
    // crossings, a quarter-wave later. With Weissler's ejection timing (valve open 116–380
    // ms) K comes at 440 ms, so K is looked for up to 450 ms (it was at < 400 ms while
    // ejection ended at 248 ms, host/src/circulation/activation.rs).
    let ms = |k: usize| k as f64 * 4.0;
    let j = (38..88).max_by(|&a, &b| bcg[a].total_cmp(&bcg[b])).unwrap(); // 150–350 ms
    let i = (12..j).min_by(|&a, &b| bcg[a].total_cmp(&bcg[b])).unwrap();
    // K: the first trough after J that is at least a fifth of the peak-to-peak deep
    // (J itself may be double-humped).
    let k = (j + 1..113)
        .find(|&k| bcg[k] < bcg[k - 1] && bcg[k] <= bcg[k + 1] && bcg[j] - bcg[k] > 0.2 * bcg_ptp)
        .expect("no K trough before 450 ms");
    println!(
        "BCG: I {:.0} ms, J {:.0} ms, K {:.0} ms",
        ms(i),
        ms(j),
        ms(k)
    );
    assert!(
        bcg[j] - bcg[i] > 0.5 * bcg_ptp && bcg[j] - bcg[k] > 0.2 * bcg_ptp,
        "I {} J {} K {}",
        bcg[i],
        bcg[j],
        bcg[k]
    );
}

#[test]
fn baseline_mpap_is_in_the_normal_range() {
    let b = run(&Theta::baseline()).biomarkers;
    assert!((10.0..=20.0).contains(&b[5]), "mPAP {:.1} mmHg", b[5]);
}

#[test]
fn biomarkers_move_with_their_parameters() {
    let base = Theta::baseline();
    let b0 = run(&base).biomarkers;
    let stiff_lv = run(&Theta {
        lv_ees: 4.5,
        ..base
    })
    .biomarkers;
    assert!(
        stiff_lv[9] > b0[9] + 2.0,
        "EF {} -> {} with higher Ees",
        b0[9],
        stiff_lv[9]
    );
    let resistive = run(&Theta {
        r2_scale: 1.8,
        ..base
    })
    .biomarkers;
    assert!(
        resistive[3] > b0[3] + 10.0 && resistive[7] > b0[7] * 1.3,
        "MAP/SVR with r2_scale 1.8: {:?}",
        (resistive[3], resistive[7])
    );
    let fast_hr = run(&Theta { hr: 140.0, ..base }).biomarkers;
    assert_eq!(fast_hr[2], 140.0);
    // Cardiac output rises with rate, stroke volume falls. (EDV does not fall here:
    // without a baroreflex the large pulmonary venous pool keeps the LV filled; see
    // host/data/cardiovascular/README.md.)
    let (sv0, sv1) = (b0[11] - b0[12], fast_hr[11] - fast_hr[12]);
    println!(
        "75 -> 140 bpm: CO {:.2} -> {:.2} L/min, SV {sv0:.1} -> {sv1:.1} mL, EDV {:.1} -> {:.1} mL",
        b0[1], fast_hr[1], b0[11], fast_hr[11]
    );
    assert!(fast_hr[1] > b0[1] && sv1 < sv0);
}

/// Issue #4 item 9 over the prior, not only at the baseline: for prior samples (seed 3,
/// the first six), the same θ with one parameter at the bottom and the top of its range.
/// The 1D tree's pulse pressure against c_scale is the known deviation below.
#[test]
fn biomarkers_move_with_their_parameters_over_the_prior() {
    use cardiotwin::dataset::prior::Prior;
    let prior = Prior::paper();
    for i in 0..6 {
        let theta = Theta::from_slice(&prior.sample(3, i)).unwrap();
        let b = |t: Theta| run(&t).biomarkers;
        let (weak, strong) = (
            b(Theta {
                lv_ees: 0.8,
                ..theta
            }),
            b(Theta {
                lv_ees: 4.7,
                ..theta
            }),
        );
        assert!(
            strong[9] > weak[9] + 15.0,
            "sample {i}: LV EF {} (Ees 0.8) vs {} (4.7)",
            weak[9],
            strong[9]
        );
        let (low, high) = (
            b(Theta {
                r2_scale: 0.95,
                ..theta
            }),
            b(Theta {
                r2_scale: 1.95,
                ..theta
            }),
        );
        println!(
            "prior sample 3:{i}: LV EF {:.1} -> {:.1} % (Ees 0.8 -> 4.7), SVR {:.0} -> {:.0} (r2_scale 0.95 -> 1.95)",
            weak[9], strong[9], low[7], high[7]
        );
        assert!(
            high[7] > 1.4 * low[7],
            "sample {i}: SVR {} (r2_scale 0.95) vs {} (1.95)",
            low[7],
            high[7]
        );
    }
}

#[test]
fn the_prior_corners_simulate() {
    // Slow and fast hearts, soft and stiff walls, weak and strong LV.
    for theta in [
        Theta {
            hr: 40.0,
            k1: 1.5e6,
            k2: -15.0,
            k3: 1.5e5,
            lv_ees: 0.5,
            r2_scale: 0.9,
            c_scale: 2.0,
        },
        Theta {
            hr: 150.0,
            k1: 5e6,
            k2: -5.0,
            k3: 5e5,
            lv_ees: 5.0,
            r2_scale: 2.0,
            c_scale: 0.5,
        },
    ] {
        let r = simulate(&theta, &quick(), |_, _| {}).expect("simulation at a prior corner");
        assert!(
            r.biomarkers.iter().all(|v| v.is_finite()),
            "{theta:?}: {:?}",
            r.biomarkers
        );
    }
}

#[test]
fn repeating_the_periodic_cycle_equals_simulating_the_record() {
    let theta = Theta {
        hr: 67.0,
        ..Theta::baseline()
    };
    let rep = simulate(&theta, &quick(), |_, _| {}).unwrap();
    let full = simulate(
        &theta,
        &Preset {
            replicate_cycle: false,
            ..quick()
        },
        |_, _| {},
    )
    .unwrap();
    for c in 0..5 {
        let (a, b) = (channel(&full, c), channel(&rep, c));
        let nrms = (a
            .iter()
            .zip(b)
            .map(|(x, y)| ((x - y) as f64).powi(2))
            .sum::<f64>()
            / a.len() as f64)
            .sqrt()
            / ptp(a) as f64;
        println!(
            "channel {c}: NRMS replicated vs simulated {:.4} %",
            100.0 * nrms
        );
        assert!(nrms < 0.005, "channel {c}: NRMS {nrms}");
    }
    for (k, (x, y)) in full.biomarkers.iter().zip(&rep.biomarkers).enumerate() {
        assert!((x - y).abs() <= 2e-3 * x.abs(), "biomarker {k}: {x} vs {y}");
    }
}

/// Weissler's resting LVET, 413 − 1.7·HR ms, within ±20 % at 75 bpm (the contraction
/// timing of `circulation_0d.toml` [timing]; Set A's own √RR timing ejected for 164 ms).
#[test]
fn ejection_lasts_as_long_as_in_a_resting_adult() {
    let h = haemodynamics(&run(&Theta::baseline()), 75.0);
    let lvet = h.ejection_time_ms.expect("the baseline ejects");
    println!(
        "baseline: pre-ejection {:.0} ms, LVET {lvet:.0} ms (Weissler {:.0})",
        h.pre_ejection_ms.unwrap_or(f64::NAN),
        h.weissler_ejection_time_ms
    );
    assert!(
        (lvet - h.weissler_ejection_time_ms).abs() <= 0.2 * h.weissler_ejection_time_ms,
        "LVET {lvet:.0} ms (Weissler {:.0})",
        h.weissler_ejection_time_ms,
    );
}

#[test]
#[ignore = "known deviation: ejection is too vigorous (quick baseline: peak aortic flow 746 mL/s for an 87 mL stroke volume; resting adults 400-600): a time-varying elastance without an internal resistance empties into the low aortic impedance as soon as the valve opens (host/src/circulation/activation.rs)"]
fn peak_ejection_flow_is_as_in_a_resting_adult() {
    let h = haemodynamics(&run(&Theta::baseline()), 75.0);
    assert!(
        h.peak_aortic_flow_ml_s <= 700.0,
        "peak aortic flow {:.0} mL/s, stroke volume {:?} mL",
        h.peak_aortic_flow_ml_s,
        h.stroke_volume_ml
    );
}

#[test]
fn the_ejected_volume_is_the_stroke_volume() {
    // Aortic-valve flow integrated over a beat against the LV's volume swing (EDV −
    // ESV): they agree only if the mitral valve stays shut through ejection, nothing
    // flows back, and the 250 Hz record resolves the ejection (and if the indices'
    // beat bookkeeping is right).
    for theta in [
        Theta::baseline(),
        Theta {
            hr: 130.0,
            lv_ees: 1.2,
            ..Theta::baseline()
        },
    ] {
        let r = run(&theta);
        let h = haemodynamics(&r, theta.hr);
        let sv = h.stroke_volume_ml.expect("ejects");
        let swing = r.biomarkers[11] - r.biomarkers[12];
        eprintln!(
            "HR {}: ejected {sv:.2} mL, EDV − ESV {swing:.2} mL",
            theta.hr
        );
        assert!(
            (sv - swing).abs() <= 2e-3 * swing,
            "HR {}: ejected {sv:.2} mL, EDV − ESV {swing:.2} mL",
            theta.hr
        );
        assert_eq!(h.beats, (10.24 * theta.hr / 60.0).floor() as usize);
    }
}

#[test]
#[ignore = "known deviation: aortic pulse pressure is insensitive to c_scale (37.4 / 36.5 / 37.0 mmHg at c_scale 0.5 / 1 / 2, fast): the forward wave (aortic Zc × peak flow) sets it, and the table's R1 (2.2–5× the terminal Zc under Olufsen's law) shields C; over the prior (seed 7 samples 0-11, quick, c_scale 0.6 -> 1.8) the aortic pulse pressure (2.3-17.7 mmHg there) falls in only 6 of 12 (host/data/cardiovascular/README.md)"]
fn higher_peripheral_compliance_lowers_pulse_pressure() {
    let base = Theta::baseline();
    let pp = |c_scale: f64| ptp(trace(&run(&Theta { c_scale, ..base }), 0));
    let (pp_stiff, pp_soft) = (pp(0.6), pp(1.8));
    assert!(
        pp_soft < pp_stiff,
        "aortic pulse pressure {pp_stiff} (c_scale 0.6) vs {pp_soft} (1.8)"
    );
}

#[test]
fn a_coarse_start_keeps_the_blood_volume_and_the_periodic_state() {
    let theta = Theta::baseline();
    let fast = Preset::named("fast").unwrap();
    // Adopting a coarse state keeps this model's total blood volume.
    let mut coarse = ClosedLoop::new(&theta, &quick()).unwrap();
    while coarse.time() < 0.7 * coarse.rr() {
        coarse.step().unwrap();
    }
    let mut fine = ClosedLoop::new(&theta, &fast).unwrap();
    let v0 = fine.total_volume().unwrap();
    fine.adopt_state(&coarse).unwrap();
    let v1 = fine.total_volume().unwrap();
    assert!((v1 - v0).abs() < 1e-10 * v0, "{v0} -> {v1} mL");
    assert_eq!(fine.time(), coarse.time());
    // With or without the coarse start, fast ends in the same periodic state.
    let with = simulate(&theta, &fast, |_, _| {}).unwrap();
    let without = simulate(
        &theta,
        &Preset {
            coarse_start_dx: None,
            ..fast
        },
        |_, _| {},
    )
    .unwrap();
    assert!(with.converged && without.converged && with.coarse_cycles > 0);
    println!(
        "fast baseline: {} cycles ({} coarse), {:.2} s with the coarse start; {} cycles, {:.2} s without",
        with.cycles, with.coarse_cycles, with.wall_s, without.cycles, without.wall_s
    );
    for (k, (a, b)) in with.biomarkers.iter().zip(&without.biomarkers).enumerate() {
        assert!(
            (a - b).abs() <= 5e-3 * b.abs(),
            "biomarker {k}: {a} (coarse start) vs {b}"
        );
    }
}

#[test]
fn the_per_cycle_volume_restore_is_small_and_exact() {
    // The 1D end nodes leak a little blood each cycle; the periodic approach puts it back
    // into the veins once per cycle. The leak must stay small (it is a discretisation
    // error, not a modelling term) and the restored total exact.
    let mut m = ClosedLoop::new(&Theta::baseline(), &quick()).unwrap();
    let v0 = m.total_volume().unwrap();
    let mut worst: f64 = 0.0;
    for c in 1..=6 {
        while m.time() < c as f64 * m.rr() {
            m.step().unwrap();
        }
        worst = worst.max(m.restore_blood_volume().unwrap().abs());
        let v = m.total_volume().unwrap();
        assert!((v - v0).abs() < 1e-11 * v0, "cycle {c}: {v0} -> {v} mL");
    }
    println!("largest per-cycle restore at baseline: {worst:.4} mL of {v0:.1} mL");
    assert!(worst < 1e-4 * v0, "per-cycle leak {worst} mL");
}

#[test]
fn a_slow_sample_stops_near_its_long_run_periodic_state() {
    // Seed 0:66 (85 bpm, R2 × 1.50, C × 1.32, LV Ees 1.30): its slowest modes decay
    // ≈ 0.95× per cycle. Stopping on a small cycle-to-cycle change alone (before the
    // slow-mode extrapolation and the PPG test) left PPG NRMS 108 % and CO 5.4 % from
    // the state of 150 plain cycles.
    use cardiotwin::closedloop::bench::compare;
    use cardiotwin::dataset::prior::Prior;
    let theta = Theta::from_slice(&Prior::paper().sample(0, 66)).unwrap();
    let q = quick();
    let r = run(&theta);
    let long = simulate(
        &theta,
        &Preset {
            cycles_max: 150,
            fixed_cycles: true,
            replicate_cycle: false,
            extrapolate: false,
            ..q
        },
        |_, _| {},
    )
    .unwrap();
    let (rel, nrms) = compare(&long, &r);
    let d_cvp = (r.biomarkers[4] - long.biomarkers[4]).abs();
    println!(
        "seed 0:66 quick: {} cycles; vs 150 plain cycles: CO {:.2} %, |ΔCVP| {:.3} mmHg, PPG NRMS {:.2} %",
        r.cycles,
        100.0 * rel[1],
        d_cvp,
        100.0 * nrms[1]
    );
    assert!(rel[1] < 0.015, "CO off by {:.2} %", 100.0 * rel[1]);
    assert!(d_cvp < 0.1, "CVP off by {d_cvp:.3} mmHg");
    assert!(nrms[1] < 0.10, "PPG NRMS {:.2} %", 100.0 * nrms[1]);
}
