//! The 55-artery systemic tree (see `simulator/data/network55/README.md` for provenance and
//! the fixes applied to the source table).

use super::AnatomyError;
use crate::sim::network::{NetworkSpec, NetworkVessel, WindkesselSpec};
use crate::sim::vessel::{Blood, Friction, TubeLaw, VesselSpec, WallThickness};
use std::path::Path;

/// The bundled tree (`simulator/data/network55/arteries_55.csv`).
pub const BUNDLED_CSV: &str = include_str!("../../data/network55/arteries_55.csv");

/// Where a terminal's blood returns to the heart.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BodyRegion {
    /// Aortic root and arch (no terminals).
    AortaTrunk,
    /// Head and arms: superior vena cava.
    Upper,
    /// Trunk and legs: inferior vena cava.
    Lower,
}

/// One artery (CGS).
#[derive(Debug, Clone, PartialEq)]
pub struct Artery {
    /// 1-based index of the classic numbering.
    pub index: usize,
    /// Name, e.g. `R. ulnar II`.
    pub name: String,
    /// Parent index (None for the ascending aorta).
    pub parent: Option<usize>,
    /// Children indices.
    pub children: Vec<usize>,
    /// Length, cm.
    pub length: f64,
    /// Reference radius, cm (no taper in the source).
    pub radius: f64,
    /// Wall thickness, cm (reference only: the paper's wall law is Olufsen's).
    pub wall_h: f64,
    /// Terminal Windkessel (R1, R2 in dyn·s/cm⁵, C in cm⁵/dyn).
    pub windkessel: Option<(f64, f64, f64)>,
    /// Head–foot angle of the source table, degrees (0 toward the head).
    pub angle_deg: f64,
    /// Venous drainage region.
    pub region: BodyRegion,
}

/// Olufsen's wall law constants (`docs/design.md` Prior): Eh/r0 = k1·exp(k2·r0) + k3.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallLaw {
    /// k1, g·s⁻²·cm⁻¹.
    pub k1: f64,
    /// k2, 1/cm.
    pub k2: f64,
    /// k3, g·s⁻²·cm⁻¹.
    pub k3: f64,
}

impl WallLaw {
    /// Olufsen 2000's values (the `--baseline` of `docs/design.md`, Baseline).
    pub const OLUFSEN: WallLaw = WallLaw {
        k1: 2e7,
        k2: -22.53,
        k3: 8.65e5,
    };
}

/// Total peripheral resistance of the tree's terminals (R1 + R2) in parallel at
/// `r2_scale = 1`, mmHg·s/mL. The source table's own total (1.417) was tuned for CO 4.5
/// L/min at MAP 107 mmHg; every terminal's total is scaled by one common factor
/// ([`ArterialTree::resistance_factor`]) that brings the parallel total to this value,
/// calibrated so that the closed-loop baseline (Olufsen's k1–k3, HR 75, both scales 1)
/// has MAP 90 mmHg (`simulator/data/cardiovascular/README.md`, "Simulator version 3").
pub const TERMINAL_RESISTANCE_MMHG_S_ML: f64 = 0.71;

/// The tube law's reference pressure P0 in every vessel, dyn/cm² (10 kPa ≈ 75 mmHg):
/// the tabulated lumen A0 is the lumen at this pressure, near diastolic (ADAN56's `Pext`,
/// the pulse-wave database's reference at diastolic pressure). The paper leaves P0
/// unstated; with P0 = 0 the prior's soft walls sat near the law's ceiling and inflated
/// the arteries up to 9× A0 (issue #21's measurement).
pub const REFERENCE_PRESSURE_DYN_CM2: f64 = 1.0e5;

/// The wall law at the centre of the paper's prior (k1 3.25e6, k2 −10, k3 3.25e5), at
/// which the terminals' characteristic impedances are tabulated once for every sample.
pub const PRIOR_CENTRE_WALL: WallLaw = WallLaw {
    k1: 3.25e6,
    k2: -10.0,
    k3: 3.25e5,
};

/// Per-sample settings applied when building the 1D network.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NetworkSettings {
    /// Wall law.
    pub wall: WallLaw,
    /// Blood.
    pub blood: Blood,
    /// Boundary-layer thickness δ for the friction term, cm.
    pub delta: f64,
    /// Factor on every terminal R2.
    pub r2_scale: f64,
    /// Factor on every terminal C.
    pub c_scale: f64,
    /// Reference pressure P0 of the tube law, dyn/cm².
    pub p0: f64,
    /// Initial venous pressure at the Windkessel outflows, dyn/cm².
    pub p_venous: f64,
}

/// The whole tree, validated: one root, parents and children agree, terminals exactly
/// the childless vessels and each with a Windkessel.
#[derive(Debug, Clone, PartialEq)]
pub struct ArterialTree {
    arteries: Vec<Artery>,
}

fn field<'a>(
    rec: &'a csv::StringRecord,
    idx: usize,
    name: &str,
    row: usize,
) -> Result<&'a str, AnatomyError> {
    rec.get(idx).ok_or_else(|| AnatomyError::Row {
        file: "arteries_55.csv".into(),
        row,
        what: format!("missing column '{name}'"),
    })
}

fn number(text: &str, name: &str, row: usize) -> Result<f64, AnatomyError> {
    text.trim().parse::<f64>().map_err(|_| AnatomyError::Row {
        file: "arteries_55.csv".into(),
        row,
        what: format!("'{name}' = '{text}' is not a number"),
    })
}

impl ArterialTree {
    /// The bundled tree.
    pub fn bundled() -> Result<Self, AnatomyError> {
        Self::parse(BUNDLED_CSV)
    }

    /// Reads a tree in the bundled file's format.
    pub fn load(path: &Path) -> Result<Self, AnatomyError> {
        let text = std::fs::read_to_string(path).map_err(|source| AnatomyError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text)
    }

    /// Parses the CSV text (comment lines start with `#`).
    pub fn parse(text: &str) -> Result<Self, AnatomyError> {
        let mut rdr = csv::ReaderBuilder::new()
            .comment(Some(b'#'))
            .from_reader(text.as_bytes());
        let headers = rdr
            .headers()
            .map_err(|e| AnatomyError::Inconsistent(format!("arteries_55.csv header: {e}")))?
            .clone();
        let col = |name: &str| {
            headers.iter().position(|h| h == name).ok_or_else(|| {
                AnatomyError::Inconsistent(format!("arteries_55.csv has no column '{name}'"))
            })
        };
        let c = [
            col("index")?,
            col("name")?,
            col("parent")?,
            col("children")?,
            col("length_cm")?,
            col("r_in_cm")?,
            col("wall_h_cm")?,
            col("R1_dyn_s_cm5")?,
            col("R2_dyn_s_cm5")?,
            col("C_cm5_per_dyn")?,
            col("angle_deg_from_head_axis")?,
            col("body_region")?,
            col("terminal")?,
        ];
        let mut arteries = Vec::new();
        for (k, rec) in rdr.records().enumerate() {
            let row = k + 1;
            let rec = rec.map_err(|e| AnatomyError::Row {
                file: "arteries_55.csv".into(),
                row,
                what: e.to_string(),
            })?;
            let f = |i: usize, n: &str| field(&rec, c[i], n, row);
            let index = number(f(0, "index")?, "index", row)? as usize;
            let parent = match f(2, "parent")?.trim() {
                "" => None,
                p => Some(number(p, "parent", row)? as usize),
            };
            let children = f(3, "children")?
                .split_whitespace()
                .map(|s| number(s, "children", row).map(|v| v as usize))
                .collect::<Result<Vec<_>, _>>()?;
            let terminal = f(12, "terminal")?.trim() == "1";
            let wk = if terminal {
                Some((
                    number(f(7, "R1_dyn_s_cm5")?, "R1_dyn_s_cm5", row)?,
                    number(f(8, "R2_dyn_s_cm5")?, "R2_dyn_s_cm5", row)?,
                    number(f(9, "C_cm5_per_dyn")?, "C_cm5_per_dyn", row)?,
                ))
            } else {
                None
            };
            let region = match f(11, "body_region")?.trim() {
                "aorta_trunk" => BodyRegion::AortaTrunk,
                "upper" => BodyRegion::Upper,
                "lower" => BodyRegion::Lower,
                other => {
                    return Err(AnatomyError::Row {
                        file: "arteries_55.csv".into(),
                        row,
                        what: format!("body_region '{other}' is not aorta_trunk, upper or lower"),
                    });
                }
            };
            arteries.push(Artery {
                index,
                name: f(1, "name")?.trim().to_string(),
                parent,
                children,
                length: number(f(4, "length_cm")?, "length_cm", row)?,
                radius: number(f(5, "r_in_cm")?, "r_in_cm", row)?,
                wall_h: number(f(6, "wall_h_cm")?, "wall_h_cm", row)?,
                windkessel: wk,
                angle_deg: number(f(10, "angle_deg_from_head_axis")?, "angle_deg", row)?,
                region,
            });
        }
        let tree = Self { arteries };
        tree.validate()?;
        Ok(tree)
    }

    fn validate(&self) -> Result<(), AnatomyError> {
        let bad = |m: String| Err(AnatomyError::Inconsistent(m));
        for (k, a) in self.arteries.iter().enumerate() {
            if a.index != k + 1 {
                return bad(format!(
                    "artery rows must be numbered 1..n in order; row {} has index {}",
                    k + 1,
                    a.index
                ));
            }
            if !(a.length > 0.0 && a.radius > 0.0) {
                return bad(format!(
                    "artery {} ({}): length and radius must be > 0",
                    a.index, a.name
                ));
            }
            for &ch in &a.children {
                match self.arteries.get(ch.wrapping_sub(1)) {
                    Some(c) if c.parent == Some(a.index) => {}
                    _ => {
                        return bad(format!(
                            "artery {} ({}) lists child {ch}, whose parent is not {}",
                            a.index, a.name, a.index
                        ));
                    }
                }
            }
            if let Some(p) = a.parent {
                match self.arteries.get(p.wrapping_sub(1)) {
                    Some(pa) if pa.children.contains(&a.index) => {}
                    _ => {
                        return bad(format!(
                            "artery {} ({}) has parent {p}, which does not list it",
                            a.index, a.name
                        ));
                    }
                }
            }
            match (&a.windkessel, a.children.is_empty()) {
                (Some((r1, r2, c)), true) if *r1 >= 0.0 && *r2 > 0.0 && *c > 0.0 => {}
                (None, false) => {}
                _ => {
                    return bad(format!(
                        "artery {} ({}): a terminal (no children) needs R1 >= 0, R2 > 0, C > 0, and only terminals have them",
                        a.index, a.name
                    ));
                }
            }
        }
        let roots = self.arteries.iter().filter(|a| a.parent.is_none()).count();
        if roots != 1 {
            return bad(format!(
                "the tree must have exactly one root, found {roots}"
            ));
        }
        Ok(())
    }

    /// All arteries, index order (artery `i` is `arteries()[i - 1]`).
    pub fn arteries(&self) -> &[Artery] {
        &self.arteries
    }

    /// The artery with this name.
    pub fn by_name(&self, name: &str) -> Option<&Artery> {
        self.arteries.iter().find(|a| a.name == name)
    }

    /// Terminal arteries (those with a Windkessel).
    pub fn terminals(&self) -> impl Iterator<Item = &Artery> {
        self.arteries.iter().filter(|a| a.windkessel.is_some())
    }

    /// The source's total resistance of the terminals (R1 + R2) in parallel, times
    /// `factor`, dyn·s/cm⁵.
    pub fn parallel_terminal_resistance(&self, factor: f64) -> f64 {
        1.0 / self
            .terminals()
            .filter_map(|a| a.windkessel)
            .map(|(r1, r2, _)| 1.0 / (factor * (r1 + r2)))
            .sum::<f64>()
    }

    /// The common factor on every terminal's total resistance that makes their parallel
    /// total [`TERMINAL_RESISTANCE_MMHG_S_ML`].
    pub fn resistance_factor(&self) -> f64 {
        TERMINAL_RESISTANCE_MMHG_S_ML * 1333.22 / self.parallel_terminal_resistance(1.0)
    }

    /// Characteristic impedance ρc0/A0 of an artery's distal end under `wall`, with c0
    /// the wave speed at the reference area (c0² = (2/3)(Eh/r0)/ρ), dyn·s/cm⁵.
    pub fn characteristic_impedance(artery: &Artery, wall: WallLaw, rho: f64) -> f64 {
        let r0 = artery.radius;
        let eh_r0 = wall.k1 * (wall.k2 * r0).exp() + wall.k3;
        let c0 = (2.0 / 3.0 * eh_r0 / rho).sqrt();
        rho * c0 / (std::f64::consts::PI * r0 * r0)
    }

    /// Every terminal's Windkessel at `r2_scale = 1`, `c_scale = 1`: (R1, R2, C) with R1
    /// the terminal vessel's characteristic impedance at the prior's centre
    /// ([`PRIOR_CENTRE_WALL`], impedance matching: no reflection of a wave arriving at
    /// that stiffness) and R2 = R_T − R1, R_T being the source's R1 + R2 times
    /// [`Self::resistance_factor`], so each terminal's total resistance is the
    /// calibrated source's. Index order of [`Self::terminals`].
    pub fn terminal_windkessels(&self, rho: f64) -> Vec<(f64, f64, f64)> {
        let f = self.resistance_factor();
        self.terminals()
            .filter_map(|a| {
                let (r1, r2, c) = a.windkessel?;
                let zc = Self::characteristic_impedance(a, PRIOR_CENTRE_WALL, rho);
                Some((zc, f * (r1 + r2) - zc, c))
            })
            .collect()
    }

    /// The 1D network for one sample: Olufsen's tube law with `settings.wall` and
    /// reference pressure `settings.p0`, the boundary-layer friction, every terminal's
    /// [`Self::terminal_windkessels`] with R2 × `r2_scale` and C × `c_scale`.
    /// Node ids: artery `i` runs from its parent's end node to node `i + 1`; the
    /// ascending aorta starts at node 1 (the inlet).
    pub fn network(&self, settings: &NetworkSettings) -> NetworkSpec {
        let mut terminals = self.terminal_windkessels(settings.blood.rho).into_iter();
        let vessels = self
            .arteries
            .iter()
            .map(|a| NetworkVessel {
                spec: VesselSpec {
                    label: a.name.clone(),
                    length: a.length,
                    r_prox: a.radius,
                    r_dist: a.radius,
                    young: 0.0,
                    h0: WallThickness::Given(a.wall_h),
                    p_ref: settings.p0,
                    gamma_profile: 2.0,
                },
                sn: a.parent.map_or(1, |p| p as i64 + 1),
                tn: a.index as i64 + 1,
                windkessel: a
                    .windkessel
                    .and_then(|_| terminals.next())
                    .map(|(r1, r2, c)| WindkesselSpec {
                        r1,
                        r2: Some(r2 * settings.r2_scale),
                        c: c * settings.c_scale,
                        p_out: settings.p_venous,
                        impedance_matching: false,
                    }),
            })
            .collect();
        NetworkSpec {
            name: "network55".into(),
            blood: settings.blood,
            tube_law: TubeLaw::Olufsen {
                k1: settings.wall.k1,
                k2: settings.wall.k2,
                k3: settings.wall.k3,
            },
            friction: Friction::BoundaryLayer {
                delta: settings.delta,
            },
            junction_pressure: Default::default(),
            vessels,
            inlet: None,
            initial_pressure: None,
            courant: None,
            file_cycles: None,
            file_tolerance: None,
        }
    }
}
