//! The bundled 55-artery tree and geometry: consistent, fixed as documented, anatomically
//! plausible, and a valid 1D network.

use cardiotwin_sim::anatomy::tree::{NetworkSettings, WallLaw};
use cardiotwin_sim::anatomy::{ArterialTree, BodyRegion, Geometry};
use cardiotwin_sim::sim::vessel::Blood;

fn tree() -> ArterialTree {
    ArterialTree::bundled().expect("bundled tree is valid")
}

#[test]
fn the_tree_has_55_arteries_and_its_terminals_have_windkessels() {
    let t = tree();
    assert_eq!(t.arteries().len(), 55);
    let terminals: Vec<_> = t.terminals().collect();
    assert_eq!(terminals.len(), 28);
    assert!(
        terminals
            .iter()
            .all(|a| a.children.is_empty() && a.region != BodyRegion::AortaTrunk)
    );
    // Total parallel terminal resistance: the README's 1.417 mmHg·s/mL.
    let g: f64 = terminals
        .iter()
        .map(|a| {
            let (r1, r2, _) = a.windkessel.unwrap();
            1.0 / (r1 + r2)
        })
        .sum();
    let r_total_mmhg_s_ml = 1.0 / g / 1333.22;
    assert!(
        (r_total_mmhg_s_ml - 1.417).abs() < 0.01,
        "{r_total_mmhg_s_ml}"
    );
}

#[test]
fn the_documented_fixes_are_in_the_bundled_copy() {
    let t = tree();
    for side in ["R.", "L."] {
        let post = t.by_name(&format!("{side} post. tibial")).unwrap();
        let ant = t.by_name(&format!("{side} ant. tibial")).unwrap();
        assert_eq!((post.length, ant.length), (28.98, 30.96), "{side} tibials");
        assert_eq!(
            t.by_name(&format!("{side} ulnar II")).unwrap().angle_deg,
            180.0
        );
    }
    assert_eq!(t.by_name("R. renal").unwrap().angle_deg, 90.0);
    assert_eq!(t.by_name("L. renal").unwrap().angle_deg, -90.0);
}

#[test]
fn malformed_tables_are_refused_with_the_row_and_field() {
    let good = cardiotwin_sim::anatomy::tree::BUNDLED_CSV;
    let bad = good.replacen("8.32,", "eight,", 1);
    let e = ArterialTree::parse(&bad).unwrap_err().to_string();
    assert!(e.contains("row 1") && e.contains("length_cm"), "{e}");
    // A child whose parent does not list it back.
    let bad = good.replacen("1,Ascending aorta,,2 3,", "1,Ascending aorta,,2,", 1);
    assert!(ArterialTree::parse(&bad).is_err());
}

#[test]
fn geometry_is_connected_and_no_chord_exceeds_its_vessel() {
    let t = tree();
    let g = Geometry::bundled(&t).expect("bundled geometry is consistent");
    assert_eq!(g.vessels().len(), 55);
    for key in ["lv", "rv", "la", "ra", "pa", "pv"] {
        assert!(g.compartment(key).is_some());
    }
    // A geometry whose child does not start at its parent's end is refused.
    let text = cardiotwin_sim::anatomy::geometry::BUNDLED_CSV;
    let moved = text.replacen(
        "artery,2,Aortic arch I,-1.939",
        "artery,2,Aortic arch I,-2.939",
        1,
    );
    assert_ne!(moved, text);
    let e = Geometry::parse(&moved, &t).unwrap_err().to_string();
    assert!(e.contains("artery 2 (Aortic arch I)"), "{e}");
}

#[test]
fn geometry_agrees_with_the_tables_head_foot_angles() {
    // Two independent descriptions: the source's head–foot angle and our 3D direction.
    let t = tree();
    let g = Geometry::bundled(&t).unwrap();
    for a in t.arteries() {
        let v = g.vessel(a.index).unwrap();
        let dz = v.end[2] - v.start[2];
        let chord =
            ((v.end[0] - v.start[0]).powi(2) + (v.end[1] - v.start[1]).powi(2) + dz * dz).sqrt();
        let cos = a.angle_deg.to_radians().cos();
        if cos.abs() > 0.8 {
            assert_eq!(
                cos.signum(),
                (dz / chord).signum(),
                "{} points the other way",
                a.name
            );
            assert!(
                (dz / chord).abs() > 0.7,
                "{}: head-foot component {:.2}",
                a.name,
                dz / chord
            );
        }
    }
}

#[test]
fn landmarks_are_where_an_adult_has_them() {
    let t = tree();
    let g = Geometry::bundled(&t).unwrap();
    let end = |name: &str| g.vessel(t.by_name(name).unwrap().index).unwrap().end;
    let z = |name: &str| end(name)[2];
    assert!(
        (18.0..28.0).contains(&z("R. carotid")),
        "carotid bifurcation {}",
        z("R. carotid")
    );
    assert!(
        (-36.0..-24.0).contains(&z("Abdominal aorta V")),
        "aortic bifurcation {}",
        z("Abdominal aorta V")
    );
    assert!(
        (-135.0..-105.0).contains(&z("R. post. tibial")),
        "ankle {}",
        z("R. post. tibial")
    );
    assert!(
        (-50.0..-35.0).contains(&z("R. ulnar II")),
        "wrist {}",
        z("R. ulnar II")
    );
    // Right is negative x, left positive; the arms hang lateral of the trunk.
    assert!(end("R. ulnar II")[0] < -12.0 && end("L. ulnar II")[0] > 12.0);
    assert!(end("R. renal")[0] < end("L. renal")[0]);
    // The heart: apex-ward LV left of the RA, LA posterior to the RV.
    let (lv, ra, la, rv) = (
        g.compartment("lv").unwrap(),
        g.compartment("ra").unwrap(),
        g.compartment("la").unwrap(),
        g.compartment("rv").unwrap(),
    );
    assert!(lv[0] > ra[0] && la[1] < rv[1]);
}

#[test]
fn the_tree_builds_a_valid_1d_network() {
    let t = tree();
    let settings = NetworkSettings {
        wall: WallLaw::OLUFSEN,
        blood: Blood {
            rho: 1.06,
            mu: 0.047,
        },
        delta: 0.1,
        r2_scale: 1.5,
        c_scale: 0.5,
        p0: cardiotwin_sim::anatomy::tree::REFERENCE_PRESSURE_DYN_CM2,
        p_venous: 5.0 * 1333.22,
    };
    let net = t.network(&settings);
    assert_eq!(net.vessels.len(), 55);
    let topo = net.topology().expect("topology");
    assert_eq!(topo.outlets.len(), 28);
    let a = t.by_name("R. ulnar II").unwrap();
    let (r1_src, r2_src, c) = a.windkessel.unwrap();
    let wk = net.vessels[a.index - 1].windkessel.as_ref().unwrap();
    let f = t.resistance_factor();
    // R1 is the terminal vessel's characteristic impedance at the prior's centre,
    // computed here from its own definition: c0² = (2/3)(k1·exp(k2·r0) + k3)/ρ.
    let r0: f64 = 0.22;
    assert_eq!(a.radius, r0);
    let eh = 3.25e6 * (-10.0 * r0).exp() + 3.25e5;
    let zc = 1.06 * (2.0 / 3.0 * eh / 1.06).sqrt() / (std::f64::consts::PI * r0 * r0);
    assert!((wk.r1 - zc).abs() < 1e-9 * zc, "R1 {} vs Zc {zc}", wk.r1);
    // R2 is the rest of the calibrated total, times r2_scale.
    let r2 = wk.r2.expect("R2");
    assert!((r2 / 1.5 - (f * (r1_src + r2_src) - zc)).abs() < 1e-9 * r2);
    // The calibrated parallel total is the documented one; the source's own is 1.417.
    let total = t.parallel_terminal_resistance(f) / 1333.22;
    assert!(
        (total - cardiotwin_sim::anatomy::tree::TERMINAL_RESISTANCE_MMHG_S_ML).abs() < 1e-9,
        "{total}"
    );
    assert!((t.parallel_terminal_resistance(1.0) / 1333.22 - 1.417).abs() < 0.01);
    assert!(f > 0.4 && f < 0.8, "resistance factor {f}");
    // Every terminal keeps a positive R2, and R1 + R2 in parallel is the calibrated total
    // whatever the impedances.
    let wks = t.terminal_windkessels(1.06);
    assert_eq!(wks.len(), 28);
    assert!(
        wks.iter().all(|&(r1, r2, _)| r1 > 0.0 && r2 > 2.0 * r1),
        "{wks:?}"
    );
    let parallel = 1.0 / wks.iter().map(|&(r1, r2, _)| 1.0 / (r1 + r2)).sum::<f64>();
    assert!((parallel / 1333.22 - total).abs() < 1e-9);
    // The reference pressure reaches every vessel.
    assert!(net.vessels.iter().all(|v| v.spec.p_ref == settings.p0));
    assert_eq!(wk.c, 0.5 * c);
}
