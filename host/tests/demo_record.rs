//! The demo record the board binaries embed (`shared/golden/demo_250hz.f32`) is the
//! `quick` simulation at the centre of the prior (`cardiotwin simulate --theta 95
//! 3.25e6 -10 3.25e5 2.75 1.45 1.25 --preset quick`): its APW, PPG and head–foot BCG
//! at 250 Hz, f32 little-endian, bit for bit. A circulation the models were trained
//! on, with known biomarkers, so the device demo's posterior can be read against a
//! truth. (Not the `--baseline`: its Olufsen wall law, k1 2e7, k2 −22.5, k3 8.65e5,
//! lies outside the prior, and the guard says so.)

use cardiotwin::closedloop::model::Theta;
use cardiotwin::closedloop::preset::Preset;
use cardiotwin::closedloop::run::simulate;
use cardiotwin::schema::prior::Prior;
use std::path::Path;

#[test]
fn the_demo_record_is_the_quick_simulation_at_the_prior_centre() {
    let centre = Prior::paper()
        .dims
        .iter()
        .map(|d| 0.5 * (d.low + d.high))
        .collect::<Vec<f64>>();
    assert_eq!(centre, [95.0, 3.25e6, -10.0, 3.25e5, 2.75, 1.45, 1.25]);
    let theta = Theta::from_slice(&centre).expect("theta");
    let r = simulate(&theta, &Preset::named("quick").expect("preset"), |_, _| {})
        .expect("simulation at the prior centre");
    let n = r.signals.len() / 5;
    assert_eq!(n, 2560);
    // Channels apw, ppg, bcg_hf: the first three of the simulator's five.
    let want: Vec<u8> = r.signals[..3 * n]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/golden/demo_250hz.f32");
    let have = std::fs::read(&path).expect("demo record");
    assert!(
        have == want,
        "{} is not the quick simulation at the prior centre: regenerate it from `cardiotwin simulate --theta 95 3.25e6 -10 3.25e5 2.75 1.45 1.25 --preset quick` (apw, ppg, bcg_hf)",
        path.display()
    );
    println!(
        "demo record: the quick simulation at the prior centre (HR {:.0} bpm, MAP {:.1} mmHg, CO {:.2} L/min)",
        r.biomarkers[2], r.biomarkers[3], r.biomarkers[1]
    );
}
