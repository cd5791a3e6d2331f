//! Parameter sets of the 0D circulation, read from the project's copies of the source
//! files (`simulator/data/cardiovascular/`): `heart_parameters.toml` and
//! `peripheral_parameters.toml` verbatim, plus `circulation_0d.toml` with the derived and
//! assumed values. Files are in mmHg/ml/s; everything here is CGS.
//!
//! The chosen heart (README there): ventricles, septum, pericardium, intrathoracic
//! pressure, PA and PV from Set B (Smith/Revie, Grigorian 2024 App. A: the paper's
//! equations (c)–(d)), and the valve resistances with them; atria, the valves' B·|Q|·Q
//! term and inertance, and the cosine-driver shapes from Set A (Liang-type ADAN-86
//! heart, the paper's (b) and drivers), with the contraction timed by Weissler's QS2
//! (`circulation_0d.toml`).

use std::path::Path;

use serde::Deserialize;

use super::MMHG;
use super::activation::{ActivationTiming, ContractionRule};
use super::error::{CircResult, CirculationError};

/// The three files, compiled in (so the binary does not depend on the working directory).
const HEART_TOML: &str = include_str!("../../data/cardiovascular/heart_parameters.toml");
const PERIPHERAL_TOML: &str = include_str!("../../data/cardiovascular/peripheral_parameters.toml");
const CHOICES_TOML: &str = include_str!("../../data/cardiovascular/circulation_0d.toml");

/// File names as reported in errors.
const HEART_FILE: &str = "heart_parameters.toml";
const PERIPHERAL_FILE: &str = "peripheral_parameters.toml";
const CHOICES_FILE: &str = "circulation_0d.toml";

// ---- raw file layout (mmHg, ml, s); unknown keys are allowed: the source files hold more.

#[derive(Deserialize)]
struct HeartFile {
    liang_4chamber: LiangSet,
    smith_septum_pericardium: SmithSet,
}

#[derive(Deserialize)]
struct LiangSet {
    la: LiangChamber,
    ra: LiangChamber,
    timing: LiangTiming,
    valves: LiangValves,
}

#[derive(Deserialize)]
#[allow(non_snake_case)]
struct LiangChamber {
    E_A: f64,
    E_B: f64,
    V0: f64,
}

#[derive(Deserialize)]
#[allow(non_snake_case)]
struct LiangTiming {
    T_s: f64,
    T_vc: f64,
    T_vr: f64,
    t_ac: f64,
    T_ac: f64,
    t_ar: f64,
    T_ar: f64,
}

#[derive(Deserialize)]
struct LiangValves {
    tricuspid: RawValve,
    pulmonary: RawValve,
    mitral: RawValve,
    aortic: RawValve,
}

#[derive(Deserialize)]
#[allow(non_snake_case)]
struct RawValve {
    R: f64,
    B: f64,
    L: f64,
}

#[derive(Deserialize)]
#[allow(non_snake_case)]
struct SmithSet {
    P_th: f64,
    lvf: RawWall,
    rvf: RawWall,
    spt: RawWall,
    pcd: RawPcd,
    circulation: SmithCirculation,
    valves: SmithValves,
}

#[derive(Deserialize)]
struct SmithValves {
    mitral: RawRl,
    aortic: RawRl,
    tricuspid: RawRl,
    pulmonary: RawRl,
}

#[derive(Deserialize)]
#[allow(non_snake_case)]
struct RawRl {
    R: f64,
    // Set B's inertances; the model keeps Set A's (README "Valves").
    #[allow(dead_code)]
    L: f64,
}

#[derive(Deserialize)]
#[allow(non_snake_case)]
struct RawWall {
    E: f64,
    Vd: f64,
    V0: f64,
    lam: f64,
    P0: f64,
}

#[derive(Deserialize)]
#[allow(non_snake_case)]
struct RawPcd {
    V0: f64,
    lam: f64,
    P0: f64,
}

#[derive(Deserialize)]
#[allow(non_snake_case)]
struct SmithCirculation {
    E_pa: f64,
    E_pu: f64,
    // Set B's PVR (2.6 WU); the model takes circulation_0d.toml [pulmonary] instead.
    #[allow(dead_code)]
    R_pul: f64,
}

#[derive(Deserialize)]
struct PeripheralFile {
    venous: RawVenous,
    pulmonary: RawPulmonary,
}

#[derive(Deserialize)]
struct RawVenous {
    superior: RawVenousRegion,
    inferior: RawVenousRegion,
}

#[derive(Deserialize)]
struct RawVenousRegion {
    venules: RawRcl,
    veins: RawRcl,
    vena_cava: RawRcl,
}

#[derive(Deserialize)]
#[allow(non_snake_case)]
struct RawRcl {
    C: f64,
    R: f64,
    L: f64,
}

#[derive(Deserialize)]
struct RawPulmonary {
    veins: RawRc,
}

#[derive(Deserialize)]
#[allow(non_snake_case)]
struct RawRc {
    C: f64,
    R: f64,
}

#[derive(Deserialize)]
#[allow(non_snake_case)]
struct RawPulmonaryChoice {
    R: f64,
    vein_compliance: String,
}

#[derive(Deserialize)]
struct ChoicesFile {
    format_version: u32,
    timing: RawTimingRule,
    valves: RawValveChoice,
    capillaries: RawCapillaries,
    lumped_arteries: RawLumped,
    pulmonary: RawPulmonaryChoice,
    initial: RawInitial,
}

#[derive(Deserialize)]
struct RawTimingRule {
    rule: String,
    reference_rr_s: f64,
    qs2_intercept_ms: Option<f64>,
    qs2_slope_ms_per_bpm: Option<f64>,
    peak_before_qs2_ms: Option<f64>,
}

#[derive(Deserialize)]
struct RawValveChoice {
    resistance_set: String,
    ejection_resistance: f64,
}

#[derive(Deserialize)]
#[allow(non_snake_case)]
struct RawCapillaries {
    superior_C: f64,
    inferior_C: f64,
}

#[derive(Deserialize)]
#[allow(non_snake_case)]
struct RawLumped {
    Zc: f64,
    C: f64,
    R_superior: f64,
    R_inferior: f64,
}

#[derive(Deserialize)]
struct RawInitial {
    mean_filling_pressure: f64,
    v_lv: f64,
    v_rv: f64,
}

// ---- CGS parameter sets

/// A ventricular free wall or the septum: time-varying elastance with exponential EDPVR,
/// P = e·Ees·(V − Vd) + (1 − e)·P0·(exp(λ(V − V0)) − 1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WallParams {
    /// End-systolic elastance Ees, dyn/cm² per cm³.
    pub e_es: f64,
    /// Unstressed (ESPVR intercept) volume Vd, cm³.
    pub v_d: f64,
    /// EDPVR zero-pressure volume V0, cm³.
    pub v_0: f64,
    /// EDPVR curvature λ, 1/cm³.
    pub lambda: f64,
    /// EDPVR scale P0, dyn/cm².
    pub p_0: f64,
}

/// Pericardium: P_pcd = P0·(exp(λ(V − V0)) − 1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PericardiumParams {
    /// Zero-pressure volume, cm³.
    pub v_0: f64,
    /// Curvature, 1/cm³.
    pub lambda: f64,
    /// Scale, dyn/cm².
    pub p_0: f64,
}

/// Liang-type atrium: P = (E_A·e_a(t) + E_B)·(V − V0).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AtriumParams {
    /// Active elastance amplitude, dyn/cm² per cm³.
    pub e_a: f64,
    /// Passive (baseline) elastance, dyn/cm² per cm³.
    pub e_b: f64,
    /// Unstressed volume, cm³.
    pub v_0: f64,
}

/// Valve coefficients of L·dQ/dt = ΔP − R·Q − B·|Q|·Q.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ValveParams {
    /// Resistance, dyn·s/cm⁵.
    pub r: f64,
    /// Flow-dependent (Bernoulli) resistance, dyn·s²/cm⁸.
    pub b: f64,
    /// Inertance, dyn·s²/cm⁵.
    pub l: f64,
}

/// The four valves.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Valves {
    /// Mitral (LA → LV).
    pub mitral: ValveParams,
    /// Aortic (LV → aortic root); its R includes [`Self::ejection_resistance`].
    pub aortic: ValveParams,
    /// Tricuspid (RA → RV).
    pub tricuspid: ValveParams,
    /// Pulmonary (RV → PA).
    pub pulmonary: ValveParams,
    /// The LV's ejection (outflow-tract and internal source) resistance in series with
    /// the aortic valve, dyn·s/cm⁵ (`circulation_0d.toml` `[valves]`), already added to
    /// `aortic.r`.
    pub ejection_resistance: f64,
}

/// One segment of a venous chain: a node (compliance) followed by its outflow R, L.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VenousStage {
    /// Compliance of the node, cm⁵/dyn (volume = C·P, unstressed volume 0).
    pub c: f64,
    /// Resistance of the outflow segment, dyn·s/cm⁵.
    pub r: f64,
    /// Inertance of the outflow segment, dyn·s²/cm⁵ (> 0).
    pub l: f64,
}

/// Systemic venous return of one body region: capillary → venule → vein → vena cava → RA.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VenousRegionParams {
    /// Stages in flow order: capillaries, venules, veins, vena cava.
    pub stages: [VenousStage; 4],
}

/// Pulmonary circulation: PA (elastance) → R_pul → PV (elastance) → R_pv,la → LA.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PulmonaryParams {
    /// PA elastance, dyn/cm² per cm³.
    pub e_pa: f64,
    /// PV elastance, dyn/cm² per cm³.
    pub e_pu: f64,
    /// Pulmonary vascular resistance PA → PV, dyn·s/cm⁵.
    pub r_pul: f64,
    /// Pulmonary-vein → LA resistance, dyn·s/cm⁵.
    pub r_pu_la: f64,
}

/// The 3-element Windkessel standing in for the 1D arterial tree.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LumpedArteriesParams {
    /// Characteristic impedance (proximal resistance), dyn·s/cm⁵.
    pub zc: f64,
    /// Total arterial compliance, cm⁵/dyn.
    pub c: f64,
    /// Peripheral resistance to the superior capillaries, dyn·s/cm⁵.
    pub r_superior: f64,
    /// Peripheral resistance to the inferior capillaries, dyn·s/cm⁵.
    pub r_inferior: f64,
    /// Nonlinear pressure–volume relation of the compartment (the 1D tree's tube laws);
    /// `None`: linear, P = V / `c`.
    pub curve: Option<super::lumped::PressureVolumeCurve>,
}

/// Initial filling.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InitialParams {
    /// Mean circulatory filling pressure every vascular compartment starts at, dyn/cm².
    pub mean_filling_pressure: f64,
    /// Initial LV volume, cm³.
    pub v_lv: f64,
    /// Initial RV volume, cm³.
    pub v_rv: f64,
}

/// Every parameter of the 0D circulation, CGS.
#[derive(Clone, Debug, PartialEq)]
pub struct CirculationParams {
    /// Heart rate, bpm.
    pub hr_bpm: f64,
    /// Driver timing at the reference RR and its scaling rule.
    pub timing: ActivationTiming,
    /// LV free wall.
    pub lvf: WallParams,
    /// RV free wall.
    pub rvf: WallParams,
    /// Septum.
    pub spt: WallParams,
    /// Pericardium (volume = V_lv + V_rv).
    pub pcd: PericardiumParams,
    /// Intrathoracic pressure on pericardium, PA and PV, dyn/cm².
    pub p_th: f64,
    /// Left atrium.
    pub la: AtriumParams,
    /// Right atrium.
    pub ra: AtriumParams,
    /// Valves.
    pub valves: Valves,
    /// Pulmonary circulation.
    pub pulmonary: PulmonaryParams,
    /// Upper-body venous return.
    pub superior: VenousRegionParams,
    /// Lower-body venous return.
    pub inferior: VenousRegionParams,
    /// Lumped stand-in for the arterial tree.
    pub lumped: LumpedArteriesParams,
    /// Initial filling.
    pub initial: InitialParams,
}

/// Baseline heart rate of `docs/design.md` (Baseline, `--baseline`).
pub const BASELINE_HR_BPM: f64 = 75.0;

fn parse<T: for<'de> Deserialize<'de>>(text: &str, file: &str) -> CircResult<T> {
    toml::from_str(text).map_err(|e| CirculationError::Toml {
        file: file.to_string(),
        message: e.to_string(),
    })
}

/// Checks a value and converts it with `scale`; `positive` demands > 0, else ≥ 0.
fn check(file: &str, key: &str, value: f64, positive: bool, scale: f64) -> CircResult<f64> {
    let ok = value.is_finite() && if positive { value > 0.0 } else { value >= 0.0 };
    if ok {
        Ok(value * scale)
    } else {
        Err(CirculationError::Value {
            file: file.to_string(),
            key: key.to_string(),
            value,
            message: if positive {
                "must be finite and > 0".into()
            } else {
                "must be finite and >= 0".into()
            },
        })
    }
}

fn finite(file: &str, key: &str, value: f64, scale: f64) -> CircResult<f64> {
    if value.is_finite() {
        Ok(value * scale)
    } else {
        Err(CirculationError::Value {
            file: file.to_string(),
            key: key.to_string(),
            value,
            message: "must be finite".into(),
        })
    }
}

fn wall(raw: &RawWall, prefix: &str) -> CircResult<WallParams> {
    let f = HEART_FILE;
    Ok(WallParams {
        e_es: check(f, &format!("{prefix}.E"), raw.E, true, MMHG)?,
        v_d: check(f, &format!("{prefix}.Vd"), raw.Vd, false, 1.0)?,
        v_0: check(f, &format!("{prefix}.V0"), raw.V0, false, 1.0)?,
        lambda: check(f, &format!("{prefix}.lam"), raw.lam, true, 1.0)?,
        p_0: check(f, &format!("{prefix}.P0"), raw.P0, true, MMHG)?,
    })
}

fn atrium(raw: &LiangChamber, prefix: &str) -> CircResult<AtriumParams> {
    let f = HEART_FILE;
    Ok(AtriumParams {
        e_a: check(f, &format!("{prefix}.E_A"), raw.E_A, false, MMHG)?,
        e_b: check(f, &format!("{prefix}.E_B"), raw.E_B, true, MMHG)?,
        v_0: check(f, &format!("{prefix}.V0"), raw.V0, false, 1.0)?,
    })
}

fn valve(raw: &RawValve, prefix: &str) -> CircResult<ValveParams> {
    let f = HEART_FILE;
    Ok(ValveParams {
        r: check(f, &format!("{prefix}.R"), raw.R, false, MMHG)?,
        b: check(f, &format!("{prefix}.B"), raw.B, false, MMHG)?,
        l: check(f, &format!("{prefix}.L"), raw.L, true, MMHG)?,
    })
}

/// The four valves: B and L from Set A (the paper's law; Set B has no B), R from the
/// set `circulation_0d.toml` `valves.resistance_set` names.
fn valves(l: &LiangSet, s: &SmithSet, choice: &RawValveChoice) -> CircResult<Valves> {
    let mut v = Valves {
        mitral: valve(&l.valves.mitral, "liang_4chamber.valves.mitral")?,
        aortic: valve(&l.valves.aortic, "liang_4chamber.valves.aortic")?,
        tricuspid: valve(&l.valves.tricuspid, "liang_4chamber.valves.tricuspid")?,
        pulmonary: valve(&l.valves.pulmonary, "liang_4chamber.valves.pulmonary")?,
        ejection_resistance: check(
            CHOICES_FILE,
            "valves.ejection_resistance",
            choice.ejection_resistance,
            false,
            MMHG,
        )?,
    };
    match choice.resistance_set.as_str() {
        "liang_4chamber" => {}
        "smith_septum_pericardium" => {
            let sv = &s.valves;
            let r = |raw: &RawRl, name: &str| {
                let key = format!("smith_septum_pericardium.valves.{name}.R");
                check(HEART_FILE, &key, raw.R, false, MMHG)
            };
            v.mitral.r = r(&sv.mitral, "mitral")?;
            v.aortic.r = r(&sv.aortic, "aortic")?;
            v.tricuspid.r = r(&sv.tricuspid, "tricuspid")?;
            v.pulmonary.r = r(&sv.pulmonary, "pulmonary")?;
        }
        other => {
            return Err(CirculationError::Toml {
                file: CHOICES_FILE.into(),
                message: format!(
                    "`valves.resistance_set` = \"{other}\": expected \"liang_4chamber\" or \"smith_septum_pericardium\""
                ),
            });
        }
    }
    v.aortic.r += v.ejection_resistance;
    Ok(v)
}

/// The contraction-duration law `circulation_0d.toml` `[timing]` names.
fn contraction_rule(t: &RawTimingRule) -> CircResult<ContractionRule> {
    let f = CHOICES_FILE;
    match t.rule.as_str() {
        "bazett_sqrt_rr" => Ok(ContractionRule::SqrtRr),
        "weissler_qs2" => {
            let need = |key: &str, v: Option<f64>| {
                v.ok_or_else(|| CirculationError::Toml {
                    file: f.into(),
                    message: format!("`timing.rule` = \"weissler_qs2\" needs `timing.{key}`"),
                })
            };
            let ms = |key: &str, v: Option<f64>, positive: bool| -> CircResult<f64> {
                check(f, &format!("timing.{key}"), need(key, v)?, positive, 1e-3)
            };
            Ok(ContractionRule::WeisslerQs2 {
                qs2_intercept_s: ms("qs2_intercept_ms", t.qs2_intercept_ms, true)?,
                qs2_slope_s_per_bpm: ms("qs2_slope_ms_per_bpm", t.qs2_slope_ms_per_bpm, false)?,
                peak_before_qs2_s: ms("peak_before_qs2_ms", t.peak_before_qs2_ms, false)?,
            })
        }
        other => Err(CirculationError::Toml {
            file: f.into(),
            message: format!(
                "`timing.rule` = \"{other}\": expected \"bazett_sqrt_rr\" or \"weissler_qs2\""
            ),
        }),
    }
}

fn venous_region(
    raw: &RawVenousRegion,
    c_capillary: f64,
    region: &str,
) -> CircResult<VenousRegionParams> {
    let f = PERIPHERAL_FILE;
    let rcl = |seg: &RawRcl, name: &str| -> CircResult<(f64, f64, f64)> {
        let p = format!("venous.{region}.{name}");
        Ok((
            check(f, &format!("{p}.C"), seg.C, true, 1.0 / MMHG)?,
            check(f, &format!("{p}.R"), seg.R, true, MMHG)?,
            check(f, &format!("{p}.L"), seg.L, true, MMHG)?,
        ))
    };
    let (c_vl, r_vl, l_vl) = rcl(&raw.venules, "venules")?;
    let (c_vn, r_vn, l_vn) = rcl(&raw.veins, "veins")?;
    let (c_vc, r_vc, l_vc) = rcl(&raw.vena_cava, "vena_cava")?;
    // The capillary node sits in the middle of the source's venule segment: its R and L
    // are halved so the chain's total resistance and inertance stay the source's.
    Ok(VenousRegionParams {
        stages: [
            VenousStage {
                c: c_capillary,
                r: 0.5 * r_vl,
                l: 0.5 * l_vl,
            },
            VenousStage {
                c: c_vl,
                r: 0.5 * r_vl,
                l: 0.5 * l_vl,
            },
            VenousStage {
                c: c_vn,
                r: r_vn,
                l: l_vn,
            },
            VenousStage {
                c: c_vc,
                r: r_vc,
                l: l_vc,
            },
        ],
    })
}

impl CirculationParams {
    /// The project's parameter set (the files compiled into the binary) at `hr_bpm`.
    pub fn baseline() -> Self {
        // The compiled-in files are covered by tests; failing here is a build defect.
        Self::from_toml_strs(HEART_TOML, PERIPHERAL_TOML, CHOICES_TOML)
            .expect("compiled-in circulation parameter files are valid (tested)")
    }

    /// Loads the three files from a directory (`heart_parameters.toml`,
    /// `peripheral_parameters.toml`, `circulation_0d.toml`).
    pub fn load_dir(dir: &Path) -> CircResult<Self> {
        let read = |name: &str| {
            let path = dir.join(name);
            std::fs::read_to_string(&path).map_err(|source| CirculationError::Io { path, source })
        };
        Self::from_toml_strs(
            &read(HEART_FILE)?,
            &read(PERIPHERAL_FILE)?,
            &read(CHOICES_FILE)?,
        )
    }

    /// Builds the parameter set from the texts of the three files.
    pub fn from_toml_strs(heart: &str, peripheral: &str, choices: &str) -> CircResult<Self> {
        let h: HeartFile = parse(heart, HEART_FILE)?;
        let p: PeripheralFile = parse(peripheral, PERIPHERAL_FILE)?;
        let c: ChoicesFile = parse(choices, CHOICES_FILE)?;
        if c.format_version != 1 {
            return Err(CirculationError::Value {
                file: CHOICES_FILE.into(),
                key: "format_version".into(),
                value: f64::from(c.format_version),
                message: "only version 1 is known".into(),
            });
        }
        let contraction = contraction_rule(&c.timing)?;
        let s = &h.smith_septum_pericardium;
        let l = &h.liang_4chamber;
        let t = &l.timing;
        let hf = HEART_FILE;
        let tk = "liang_4chamber.timing";
        let t_s = check(hf, &format!("{tk}.T_s"), t.T_s, true, 1.0)?;
        let frac = |key: &str, v: f64| check(hf, &format!("{tk}.{key}"), v, true, t_s);
        let timing = ActivationTiming::from_source(
            frac("T_vc", t.T_vc)?,
            frac("T_vr", t.T_vr)?,
            frac("t_ac", t.t_ac)?,
            frac("T_ac", t.T_ac)?,
            frac("t_ar", t.t_ar)?,
            frac("T_ar", t.T_ar)?,
            t_s,
            check(
                CHOICES_FILE,
                "timing.reference_rr_s",
                c.timing.reference_rr_s,
                true,
                1.0,
            )?,
            contraction,
        )
        .map_err(|message| CirculationError::Toml {
            file: hf.into(),
            message: format!("`{tk}`: {message}"),
        })?;
        let pcd = PericardiumParams {
            v_0: check(hf, "smith_septum_pericardium.pcd.V0", s.pcd.V0, false, 1.0)?,
            lambda: check(hf, "smith_septum_pericardium.pcd.lam", s.pcd.lam, true, 1.0)?,
            p_0: check(hf, "smith_septum_pericardium.pcd.P0", s.pcd.P0, true, MMHG)?,
        };
        let circ = "smith_septum_pericardium.circulation";
        let pulmonary = PulmonaryParams {
            e_pa: check(hf, &format!("{circ}.E_pa"), s.circulation.E_pa, true, MMHG)?,
            e_pu: match c.pulmonary.vein_compliance.as_str() {
                // ADAN-86's pulmonary veins (pvn, ≈ 20 mL/mmHg): circulation_0d.toml
                // [pulmonary] says why Set B's 137 mL/mmHg is not used.
                "adan86_pvn" => {
                    1.0 / check(
                        PERIPHERAL_FILE,
                        "pulmonary.veins.C",
                        p.pulmonary.veins.C,
                        true,
                        1.0 / MMHG,
                    )?
                }
                "smith_e_pu" => check(hf, &format!("{circ}.E_pu"), s.circulation.E_pu, true, MMHG)?,
                other => {
                    return Err(CirculationError::Toml {
                        file: CHOICES_FILE.into(),
                        message: format!(
                            "pulmonary.vein_compliance = '{other}' is not 'adan86_pvn' or 'smith_e_pu'"
                        ),
                    });
                }
            },
            // Set B's R_pul (PVR 2.6 WU) is replaced by a normal adult PVR
            // (circulation_0d.toml [pulmonary]); it stays in the heart file as the source.
            r_pul: check(CHOICES_FILE, "pulmonary.R", c.pulmonary.R, true, MMHG)?,
            r_pu_la: check(
                PERIPHERAL_FILE,
                "pulmonary.veins.R",
                p.pulmonary.veins.R,
                true,
                MMHG,
            )?,
        };
        let cf = CHOICES_FILE;
        let superior = venous_region(
            &p.venous.superior,
            check(
                cf,
                "capillaries.superior_C",
                c.capillaries.superior_C,
                true,
                1.0 / MMHG,
            )?,
            "superior",
        )?;
        let inferior = venous_region(
            &p.venous.inferior,
            check(
                cf,
                "capillaries.inferior_C",
                c.capillaries.inferior_C,
                true,
                1.0 / MMHG,
            )?,
            "inferior",
        )?;
        let la = &c.lumped_arteries;
        let lumped = LumpedArteriesParams {
            zc: check(cf, "lumped_arteries.Zc", la.Zc, false, MMHG)?,
            c: check(cf, "lumped_arteries.C", la.C, true, 1.0 / MMHG)?,
            r_superior: check(cf, "lumped_arteries.R_superior", la.R_superior, true, MMHG)?,
            r_inferior: check(cf, "lumped_arteries.R_inferior", la.R_inferior, true, MMHG)?,
            curve: None,
        };
        let initial = InitialParams {
            mean_filling_pressure: finite(
                cf,
                "initial.mean_filling_pressure",
                c.initial.mean_filling_pressure,
                MMHG,
            )?,
            v_lv: check(cf, "initial.v_lv", c.initial.v_lv, true, 1.0)?,
            v_rv: check(cf, "initial.v_rv", c.initial.v_rv, true, 1.0)?,
        };
        Ok(Self {
            hr_bpm: BASELINE_HR_BPM,
            timing,
            lvf: wall(&s.lvf, "smith_septum_pericardium.lvf")?,
            rvf: wall(&s.rvf, "smith_septum_pericardium.rvf")?,
            spt: wall(&s.spt, "smith_septum_pericardium.spt")?,
            pcd,
            p_th: finite(hf, "smith_septum_pericardium.P_th", s.P_th, MMHG)?,
            la: atrium(&l.la, "liang_4chamber.la")?,
            ra: atrium(&l.ra, "liang_4chamber.ra")?,
            valves: valves(l, s, &c.valves)?,
            pulmonary,
            superior,
            inferior,
            lumped,
            initial,
        })
    }

    /// Sets the heart rate (bpm; the prior's range is 40–150).
    pub fn with_hr(mut self, hr_bpm: f64) -> Self {
        self.hr_bpm = hr_bpm;
        self
    }

    /// Sets the LV free-wall end-systolic elastance, given in mmHg/ml (the prior's `lv_ees`).
    pub fn with_lv_ees_mmhg_per_ml(mut self, ees: f64) -> Self {
        self.lvf.e_es = ees * MMHG;
        self
    }

    /// Sets the mean circulatory filling pressure of the initial state, mmHg.
    pub fn with_filling_pressure_mmhg(mut self, p: f64) -> Self {
        self.initial.mean_filling_pressure = p * MMHG;
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compiled_in_files_load() {
        let p = CirculationParams::baseline();
        assert!((p.lvf.e_es / MMHG - 2.8798).abs() < 1e-12);
        assert!((p.valves.aortic.b / MMHG - 1.5e-5).abs() < 1e-18);
        // Capillary + venule halves add back to the source's venule resistance (0.14).
        let s = &p.superior.stages;
        assert!(((s[0].r + s[1].r) / MMHG - 0.14).abs() < 1e-12);
        // The pulmonary veins are ADAN-86's (20.5 mL/mmHg), Set B's 137 on request.
        assert!((MMHG / p.pulmonary.e_pu - 20.5).abs() < 1e-9);
        let smith = CHOICES_TOML.replace(
            "vein_compliance = \"adan86_pvn\"",
            "vein_compliance = \"smith_e_pu\"",
        );
        let q = CirculationParams::from_toml_strs(HEART_TOML, PERIPHERAL_TOML, &smith).unwrap();
        assert!((q.pulmonary.e_pu / MMHG - 0.0073).abs() < 1e-12);
        let bad = CHOICES_TOML.replace(
            "vein_compliance = \"adan86_pvn\"",
            "vein_compliance = \"x\"",
        );
        let e = CirculationParams::from_toml_strs(HEART_TOML, PERIPHERAL_TOML, &bad).unwrap_err();
        assert!(e.to_string().contains("vein_compliance"), "{e}");
    }

    #[test]
    fn valve_resistances_are_set_b_with_set_a_bernoulli_and_inertance() {
        let v = CirculationParams::baseline().valves;
        let r = |x: &ValveParams| x.r / MMHG;
        // The aortic valve's R carries the LV ejection resistance in series (0.09).
        assert!((v.ejection_resistance / MMHG - 0.09).abs() < 1e-15);
        let got = [
            r(&v.mitral),
            r(&v.aortic) - v.ejection_resistance / MMHG,
            r(&v.tricuspid),
            r(&v.pulmonary),
        ];
        for (g, want) in got.iter().zip([0.0158, 0.0180, 0.0237, 0.0055]) {
            assert!((g - want).abs() < 1e-12, "{got:?}");
        }
        assert!((v.mitral.b / MMHG - 1.0e-5).abs() < 1e-18);
        assert!((v.aortic.l / MMHG - 5.0e-4).abs() < 1e-15);
        let liang = CHOICES_TOML.replace(
            "resistance_set = \"smith_septum_pericardium\"",
            "resistance_set = \"liang_4chamber\"",
        );
        let p = CirculationParams::from_toml_strs(HEART_TOML, PERIPHERAL_TOML, &liang).unwrap();
        assert!((p.valves.aortic.r / MMHG - 0.0015 - 0.09).abs() < 1e-12);
        let bad = CHOICES_TOML.replace(
            "resistance_set = \"smith_septum_pericardium\"",
            "resistance_set = \"smith\"",
        );
        let err = CirculationParams::from_toml_strs(HEART_TOML, PERIPHERAL_TOML, &bad)
            .expect_err("an unknown set must be an error");
        assert!(err.to_string().contains("valves.resistance_set"), "{err}");
    }

    #[test]
    fn the_weissler_rule_names_a_missing_key() {
        let choices = CHOICES_TOML.replace("peak_before_qs2_ms = 28.0", "");
        let err = CirculationParams::from_toml_strs(HEART_TOML, PERIPHERAL_TOML, &choices)
            .expect_err("a missing key must be an error");
        assert!(
            err.to_string().contains("timing.peak_before_qs2_ms"),
            "{err}"
        );
    }

    #[test]
    fn missing_key_is_named() {
        let heart = HEART_TOML.replace("E_B = 0.09", "E_BX = 0.09");
        let err = CirculationParams::from_toml_strs(&heart, PERIPHERAL_TOML, CHOICES_TOML)
            .expect_err("a missing key must be an error");
        let msg = err.to_string();
        assert!(msg.contains("E_B") && msg.contains(HEART_FILE), "{msg}");
    }

    #[test]
    fn bad_value_is_named() {
        let choices = CHOICES_TOML.replace("superior_C = 1.67", "superior_C = -1.0");
        let err = CirculationParams::from_toml_strs(HEART_TOML, PERIPHERAL_TOML, &choices)
            .expect_err("a negative compliance must be an error");
        assert!(err.to_string().contains("capillaries.superior_C"), "{err}");
    }
}
