//! Periodic-state study: presets against a long plain run of themselves.
use cardiotwin::closedloop::bench::compare;
use cardiotwin::closedloop::model::Theta;
use cardiotwin::closedloop::preset::Preset;
use cardiotwin::closedloop::run::simulate;
use cardiotwin::dataset::prior::Prior;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let n: u64 = args[1].parse()?;
    let base = Preset::named(&args[2])?;
    let long: usize = args[3].parse()?;
    let seed: u64 = 0;
    let prior = Prior::paper();
    let cfgs: Vec<(&str, Preset)> = vec![
        (
            "plain",
            Preset {
                extrapolate: false,
                tol_ppg: f64::INFINITY,
                ..base
            },
        ),
        ("new", base),
        (
            "ppg.006",
            Preset {
                tol_ppg: 0.006,
                ..base
            },
        ),
        (
            "ppg.01",
            Preset {
                tol_ppg: 0.01,
                ..base
            },
        ),
        (
            "noppg",
            Preset {
                tol_ppg: f64::INFINITY,
                ..base
            },
        ),
    ];
    let mut acc = vec![(0usize, 0.0f64, 0.0f64, 0.0f64, 0.0f64, Vec::<f64>::new()); cfgs.len()];
    for i in 0..n {
        let theta = Theta::from_slice(&prior.sample(seed, i))?;
        let truth = simulate(
            &theta,
            &Preset {
                cycles_max: long,
                fixed_cycles: true,
                replicate_cycle: false,
                coarse_start_dx: None,
                start_from: None,
                extrapolate: false,
                ..base
            },
            |_, _| {},
        )?;
        for (k, (_, p)) in cfgs.iter().enumerate() {
            let r = simulate(&theta, p, |_, _| {})?;
            let (rel, nrms) = compare(&truth, &r);
            let a = &mut acc[k];
            a.0 += r.cycles;
            a.1 += r.wall_s;
            a.2 = a.2.max((r.biomarkers[4] - truth.biomarkers[4]).abs());
            a.3 = a.3.max(rel[1]);
            a.4 = a.4.max(nrms[1]);
            a.5.push(nrms[1]);
        }
    }
    for (k, (name, _)) in cfgs.iter().enumerate() {
        let a = &mut acc[k];
        a.5.sort_by(f64::total_cmp);
        let p90 = a.5[(a.5.len() * 9 / 10).min(a.5.len() - 1)];
        println!(
            "{name:8} cycles {:.1} s {:.3} | max |dCVP| {:.3} mmHg, max CO rel {:.4}, PPG NRMS max {:.4} p90 {:.4}",
            a.0 as f64 / n as f64,
            a.1 / n as f64,
            a.2,
            a.3,
            a.4,
            p90
        );
    }
    Ok(())
}
