//! Network description (graph of vessels joined at numbered nodes, openBF `sn`/`tn`)
//! and the reader for openBF YAML network files (SI units, converted to CGS here).
//!
//! Keys read (everything else is an error naming the key and the vessel):
//! - top level: `project_name`, `inlet_file` (default `<project_name>_inlet.dat` beside
//!   the YAML, as openBF), `write_results`, `output_directory` (accepted, unused),
//!   `blood {rho, mu}`, `solver {Ccfl, cycles, jump, convergence_tolerance}`
//!   (Ccfl is the default Courant number; the others are openBF run settings, recorded
//!   but not used: this solver's cycle cap and tolerance are its own options), `network`,
//!   and the optional cardiotwin extension block `cardiotwin {tube_law, k1, k2, k3,
//!   friction, delta, junction_pressure, initial_pressure}`.
//! - per vessel: `label, sn, tn, L, E, R0 | Rp [Rd], h0, M, gamma_profile, Pext, outlet,
//!   R1, R2, Cc, inlet_impedance_matching, Pout, to_save`. `gamma profile` (with a space,
//!   as in the Matthys 2007 file, which openBF silently ignores) is read as `gamma_profile`.
//!   `M` (openBF's node count) is accepted but the grid comes from the `dx` option.
//!   A terminal with `R1` and `Cc` but no `R2` is openBF's two-element Windkessel: `R1` is
//!   the total peripheral resistance; it is realised as an impedance-matched RCR
//!   (R1 = ρc0/A0 at the outlet, R2 = R1_file − ρc0/A0).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::boundary::FlowTable;

/// The five openBF benchmark networks of Boileau et al. 2015 shipped with the crate
/// (`simulator/data/boileau2015/`, each with its inlet and reference waveforms).
pub const BENCHMARK_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/data/boileau2015");
use super::error::{SimError, SimResult};
use super::junction::{JunctionPressure, MAX_MEMBERS};
use super::vessel::{Blood, Friction, TubeLaw, VesselSpec, WallThickness};

/// SI → CGS factors.
pub mod si {
    /// m → cm.
    pub const LENGTH: f64 = 100.0;
    /// Pa → dyn/cm².
    pub const PRESSURE: f64 = 10.0;
    /// kg/m³ → g/cm³.
    pub const DENSITY: f64 = 1e-3;
    /// Pa·s → poise.
    pub const VISCOSITY: f64 = 10.0;
    /// Pa·s/m³ → dyn·s/cm⁵.
    pub const RESISTANCE: f64 = 1e-5;
    /// m³/Pa → cm⁵/dyn.
    pub const COMPLIANCE: f64 = 1e5;
}

/// Terminal Windkessel parameters (CGS).
#[derive(Clone, Debug, PartialEq)]
pub struct WindkesselSpec {
    /// R1, dyn·s/cm⁵. With `r2 == None` this is the total resistance (two-element WK).
    pub r1: f64,
    /// R2, dyn·s/cm⁵.
    pub r2: Option<f64>,
    /// C, cm⁵/dyn.
    pub c: f64,
    /// Outflow (venous) pressure, dyn/cm².
    pub p_out: f64,
    /// R1 follows the characteristic impedance of the outlet (openBF `inlet_impedance_matching`).
    pub impedance_matching: bool,
}

/// A vessel of the network with its place in the graph.
#[derive(Clone, Debug, PartialEq)]
pub struct NetworkVessel {
    /// Geometry and wall.
    pub spec: VesselSpec,
    /// Start node id.
    pub sn: i64,
    /// End node id.
    pub tn: i64,
    /// Windkessel, for terminal vessels.
    pub windkessel: Option<WindkesselSpec>,
}

/// A whole network, CGS, as read from a file or built in code.
#[derive(Clone, Debug, PartialEq)]
pub struct NetworkSpec {
    /// Project name.
    pub name: String,
    /// Blood.
    pub blood: Blood,
    /// Tube law of every vessel.
    pub tube_law: TubeLaw,
    /// Friction model of every vessel.
    pub friction: Friction,
    /// Pressure continuity at junctions.
    pub junction_pressure: JunctionPressure,
    /// The vessels.
    pub vessels: Vec<NetworkVessel>,
    /// Prescribed inlet flow (None when a 0D model is coupled instead).
    pub inlet: Option<FlowTable>,
    /// Uniform initial pressure, dyn/cm² (None: estimated from mean inflow × resistance).
    pub initial_pressure: Option<f64>,
    /// Courant number from the file (`solver.Ccfl`).
    pub courant: Option<f64>,
    /// openBF's `solver.cycles` (recorded only).
    pub file_cycles: Option<u32>,
    /// openBF's `solver.convergence_tolerance` (recorded only).
    pub file_tolerance: Option<f64>,
}

/// The graph derived from `sn`/`tn`.
#[derive(Clone, Debug, PartialEq)]
pub struct Topology {
    /// Index of the inlet vessel.
    pub inlet: usize,
    /// Indices of terminal vessels.
    pub outlets: Vec<usize>,
    /// Junction nodes: (node id, vessels ending there, vessels starting there).
    pub junctions: Vec<(i64, Vec<usize>, Vec<usize>)>,
}

impl NetworkSpec {
    /// Checks the graph: one inlet, a Windkessel at every terminal and nowhere else,
    /// junctions with something entering and leaving, unique labels.
    pub fn topology(&self) -> SimResult<Topology> {
        let err = |m: String| SimError::Network(m);
        if self.vessels.is_empty() {
            return Err(err("no vessels".into()));
        }
        let mut labels = BTreeSet::new();
        let mut ends: BTreeMap<i64, Vec<usize>> = BTreeMap::new();
        let mut starts: BTreeMap<i64, Vec<usize>> = BTreeMap::new();
        for (k, v) in self.vessels.iter().enumerate() {
            if !labels.insert(v.spec.label.as_str()) {
                return Err(err(format!("duplicate vessel label '{}'", v.spec.label)));
            }
            if v.spec.label.is_empty()
                || v.spec.label.contains(['/', '\\'])
                || v.spec.label.starts_with('.')
            {
                return Err(err(format!(
                    "vessel label '{}' cannot be a file name",
                    v.spec.label
                )));
            }
            if v.sn == v.tn {
                return Err(err(format!(
                    "vessel '{}' has sn == tn == {}",
                    v.spec.label, v.sn
                )));
            }
            ends.entry(v.tn).or_default().push(k);
            starts.entry(v.sn).or_default().push(k);
        }
        let inlets: Vec<usize> = (0..self.vessels.len())
            .filter(|&k| !ends.contains_key(&self.vessels[k].sn))
            .collect();
        if inlets.len() != 1 {
            let names: Vec<&str> = inlets
                .iter()
                .map(|&k| self.vessels[k].spec.label.as_str())
                .collect();
            return Err(err(format!(
                "exactly one inlet vessel (whose sn is no vessel's tn) is supported, found {}: [{}]",
                inlets.len(),
                names.join(", ")
            )));
        }
        if starts[&self.vessels[inlets[0]].sn].len() != 1 {
            return Err(err("the inlet node must start exactly one vessel".into()));
        }
        let mut outlets = Vec::new();
        let mut junctions = Vec::new();
        for (k, v) in self.vessels.iter().enumerate() {
            let terminal = !starts.contains_key(&v.tn);
            match (terminal, &v.windkessel) {
                (true, None) => {
                    return Err(SimError::VesselConfig {
                        path: PathBuf::new(),
                        vessel: v.spec.label.clone(),
                        message: "terminal vessel needs Windkessel parameters R1, (R2), Cc".into(),
                    });
                }
                (false, Some(_)) => {
                    return Err(SimError::VesselConfig {
                        path: PathBuf::new(),
                        vessel: v.spec.label.clone(),
                        message: format!(
                            "has Windkessel parameters but its tn = {} continues into other vessels",
                            v.tn
                        ),
                    });
                }
                (true, Some(_)) => {
                    if ends[&v.tn].len() != 1 {
                        return Err(err(format!(
                            "terminal node {} is the end of several vessels",
                            v.tn
                        )));
                    }
                    outlets.push(k);
                }
                (false, None) => {}
            }
        }
        for (&node, out) in &starts {
            if let Some(inc) = ends.get(&node) {
                if inc.len() + out.len() > MAX_MEMBERS {
                    return Err(err(format!(
                        "junction {node} joins more than {MAX_MEMBERS} vessels"
                    )));
                }
                junctions.push((node, inc.clone(), out.clone()));
            }
        }
        Ok(Topology {
            inlet: inlets[0],
            outlets,
            junctions,
        })
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    project_name: String,
    inlet_file: Option<String>,
    #[allow(dead_code)]
    write_results: Option<Vec<String>>,
    #[allow(dead_code)]
    output_directory: Option<String>,
    blood: RawBlood,
    solver: Option<RawSolver>,
    network: Vec<serde_norway::Value>,
    cardiotwin: Option<RawExtension>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBlood {
    rho: f64,
    mu: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
struct RawSolver {
    Ccfl: Option<f64>,
    cycles: Option<u32>,
    #[allow(dead_code)]
    jump: Option<u32>,
    convergence_tolerance: Option<f64>,
}

/// cardiotwin's own keys (SI like the rest of the file).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawExtension {
    /// "benchmark" (default) or "olufsen".
    tube_law: Option<String>,
    /// Olufsen k1, Pa.
    k1: Option<f64>,
    /// Olufsen k2, 1/m.
    k2: Option<f64>,
    /// Olufsen k3, Pa.
    k3: Option<f64>,
    /// "profile" (default for benchmark) or "boundary_layer" (default for olufsen).
    friction: Option<String>,
    /// Boundary-layer thickness, m (default √(νT/2π)).
    delta: Option<f64>,
    /// "static" (default) or "total".
    junction_pressure: Option<String>,
    /// Uniform initial pressure, Pa.
    initial_pressure: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawVessel {
    label: String,
    sn: i64,
    tn: i64,
    #[serde(rename = "L")]
    length: f64,
    #[serde(rename = "E")]
    young: Option<f64>,
    #[serde(rename = "R0")]
    r0: Option<f64>,
    #[serde(rename = "Rp")]
    rp: Option<f64>,
    #[serde(rename = "Rd")]
    rd: Option<f64>,
    h0: Option<f64>,
    #[serde(rename = "M")]
    #[allow(dead_code)]
    m: Option<u64>,
    #[serde(alias = "gamma profile")]
    gamma_profile: Option<f64>,
    #[serde(rename = "Pext")]
    pext: Option<f64>,
    outlet: Option<String>,
    #[serde(rename = "R1")]
    r1: Option<f64>,
    #[serde(rename = "R2")]
    r2: Option<f64>,
    #[serde(rename = "Cc")]
    cc: Option<f64>,
    inlet_impedance_matching: Option<bool>,
    #[serde(rename = "Pout")]
    pout: Option<f64>,
    #[allow(dead_code)]
    to_save: Option<bool>,
}

/// Reads an openBF YAML network and its inlet file.
pub fn read_openbf_yaml(path: &Path) -> SimResult<NetworkSpec> {
    let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let dir = path.parent().unwrap_or(Path::new("."));
    parse_openbf_yaml(&text, path, dir)
}

/// Parses openBF YAML text; `path` is used in messages and `dir` to find the inlet file.
pub fn parse_openbf_yaml(text: &str, path: &Path, dir: &Path) -> SimResult<NetworkSpec> {
    let yaml_err = |message: String| SimError::Yaml {
        path: path.to_path_buf(),
        message,
    };
    let raw: RawFile = serde_norway::from_str(text).map_err(|e| yaml_err(e.to_string()))?;
    let blood = Blood {
        rho: raw.blood.rho * si::DENSITY,
        mu: raw.blood.mu * si::VISCOSITY,
    };
    if !(blood.rho > 0.0 && blood.mu >= 0.0 && blood.rho.is_finite() && blood.mu.is_finite()) {
        return Err(yaml_err(format!(
            "blood: rho must be > 0 and mu >= 0, got {:?}",
            raw.blood.rho
        )));
    }
    let inlet_name = raw
        .inlet_file
        .clone()
        .unwrap_or_else(|| format!("{}_inlet.dat", raw.project_name));
    let inlet = FlowTable::from_dat_file(&dir.join(&inlet_name))?;
    let period = inlet.period();

    let ext = raw.cardiotwin;
    let (mut tube_law, mut friction, mut junction_pressure, mut initial_pressure) = (
        TubeLaw::Benchmark,
        Friction::Profile,
        JunctionPressure::Static,
        None,
    );
    if let Some(x) = &ext {
        let ext_err = |m: String| yaml_err(format!("cardiotwin: {m}"));
        let olufsen = match x.tube_law.as_deref() {
            None | Some("benchmark") => false,
            Some("olufsen") => true,
            Some(o) => {
                return Err(ext_err(format!(
                    "tube_law must be 'benchmark' or 'olufsen', got '{o}'"
                )));
            }
        };
        if olufsen {
            let need = |v: Option<f64>, k: &str| {
                v.ok_or_else(|| ext_err(format!("tube_law olufsen needs {k}")))
            };
            tube_law = TubeLaw::Olufsen {
                k1: need(x.k1, "k1")? * si::PRESSURE,
                k2: need(x.k2, "k2")? / si::LENGTH,
                k3: need(x.k3, "k3")? * si::PRESSURE,
            };
        } else if x.k1.is_some() || x.k2.is_some() || x.k3.is_some() {
            return Err(ext_err("k1, k2, k3 apply only to tube_law: olufsen".into()));
        }
        let default_delta = (blood.nu() * period / (2.0 * std::f64::consts::PI)).sqrt();
        let delta = x.delta.map(|d| d * si::LENGTH).unwrap_or(default_delta);
        friction = match (x.friction.as_deref(), olufsen) {
            (Some("profile"), _) | (None, false) => Friction::Profile,
            (Some("boundary_layer"), _) | (None, true) => Friction::BoundaryLayer { delta },
            (Some(o), _) => {
                return Err(ext_err(format!(
                    "friction must be 'profile' or 'boundary_layer', got '{o}'"
                )));
            }
        };
        junction_pressure = match x.junction_pressure.as_deref() {
            None | Some("static") => JunctionPressure::Static,
            Some("total") => JunctionPressure::Total,
            Some(o) => {
                return Err(ext_err(format!(
                    "junction_pressure must be 'static' or 'total', got '{o}'"
                )));
            }
        };
        initial_pressure = x.initial_pressure.map(|p| p * si::PRESSURE);
    }

    let mut vessels = Vec::with_capacity(raw.network.len());
    for (k, value) in raw.network.into_iter().enumerate() {
        let label = value
            .get("label")
            .and_then(|l| l.as_str())
            .map(str::to_owned)
            .unwrap_or_else(|| format!("#{}", k + 1));
        let verr = |message: String| SimError::VesselConfig {
            path: path.to_path_buf(),
            vessel: label.clone(),
            message,
        };
        let rv: RawVessel = serde_norway::from_value(value).map_err(|e| verr(e.to_string()))?;
        let rp = rv
            .rp
            .or(rv.r0)
            .ok_or_else(|| verr("missing field `R0` (or `Rp`)".into()))?;
        let rd = rv.rd.unwrap_or(rp);
        let young = match (tube_law, rv.young) {
            (TubeLaw::Benchmark, None) => return Err(verr("missing field `E`".into())),
            (_, e) => e.unwrap_or(0.0) * si::PRESSURE,
        };
        let is_wk = rv.r1.is_some() || rv.r2.is_some() || rv.cc.is_some() || rv.outlet.is_some();
        let windkessel = if is_wk {
            match rv.outlet.as_deref() {
                None | Some("wk3") | Some("wk2") => {}
                Some(o) => {
                    return Err(verr(format!(
                        "outlet '{o}' is not supported (only wk3/wk2)"
                    )));
                }
            }
            let r1 = rv.r1.ok_or_else(|| verr("missing field `R1`".into()))?;
            let cc = rv.cc.ok_or_else(|| verr("missing field `Cc`".into()))?;
            Some(WindkesselSpec {
                r1: r1 * si::RESISTANCE,
                r2: rv.r2.map(|r| r * si::RESISTANCE),
                c: cc * si::COMPLIANCE,
                p_out: rv.pout.unwrap_or(0.0) * si::PRESSURE,
                impedance_matching: rv.inlet_impedance_matching.unwrap_or(false),
            })
        } else {
            if rv.inlet_impedance_matching.is_some() || rv.pout.is_some() {
                return Err(verr(
                    "inlet_impedance_matching/Pout given without a Windkessel".into(),
                ));
            }
            None
        };
        vessels.push(NetworkVessel {
            spec: VesselSpec {
                label: rv.label,
                length: rv.length * si::LENGTH,
                r_prox: rp * si::LENGTH,
                r_dist: rd * si::LENGTH,
                young,
                h0: match rv.h0 {
                    Some(h) => WallThickness::Given(h * si::LENGTH),
                    None => WallThickness::Empirical,
                },
                p_ref: rv.pext.unwrap_or(0.0) * si::PRESSURE,
                // openBF's default profile exponent.
                gamma_profile: rv.gamma_profile.unwrap_or(2.0),
            },
            sn: rv.sn,
            tn: rv.tn,
            windkessel,
        });
    }
    let (courant, file_cycles, file_tolerance) = match raw.solver {
        Some(s) => (s.Ccfl, s.cycles, s.convergence_tolerance),
        None => (None, None, None),
    };
    let spec = NetworkSpec {
        name: raw.project_name,
        blood,
        tube_law,
        friction,
        junction_pressure,
        vessels,
        inlet: Some(inlet),
        initial_pressure,
        courant,
        file_cycles,
        file_tolerance,
    };
    spec.topology().map_err(|e| match e {
        SimError::VesselConfig {
            vessel, message, ..
        } => SimError::VesselConfig {
            path: path.to_path_buf(),
            vessel,
            message,
        },
        other => other,
    })?;
    Ok(spec)
}
