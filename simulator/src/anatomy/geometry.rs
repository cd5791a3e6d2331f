//! 3D positions of the arteries, heart chambers and pulmonary compartments: the lever
//! arms of the velocity BCG. Frame: origin at the aortic valve, x = subject's left,
//! y = anterior, z = cranial, cm (assumptions in `simulator/data/network55/README.md`).

use super::{AnatomyError, ArterialTree};
use std::path::Path;

/// The bundled geometry (`simulator/data/network55/geometry_55.csv`).
pub const BUNDLED_CSV: &str = include_str!("../../data/network55/geometry_55.csv");

/// A point or vector in the body frame, cm.
pub type Vec3 = [f64; 3];

/// One artery's placement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VesselPlacement {
    /// Proximal end.
    pub start: Vec3,
    /// Distal end.
    pub end: Vec3,
    /// Centre of mass.
    pub centre: Vec3,
}

/// A 0D compartment with a position (heart chamber or pulmonary compartment).
#[derive(Debug, Clone, PartialEq)]
pub struct Compartment {
    /// Key: `lv`, `rv`, `la`, `ra`, `pa`, `pv`.
    pub key: String,
    /// Description.
    pub name: String,
    /// Centre of mass.
    pub centre: Vec3,
}

/// Positions of every artery (index order) and of the 0D compartments.
#[derive(Debug, Clone, PartialEq)]
pub struct Geometry {
    vessels: Vec<VesselPlacement>,
    compartments: Vec<Compartment>,
}

fn chord(a: Vec3, b: Vec3) -> f64 {
    ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2) + (b[2] - a[2]).powi(2)).sqrt()
}

impl Geometry {
    /// The bundled geometry, checked against the bundled tree.
    pub fn bundled(tree: &ArterialTree) -> Result<Self, AnatomyError> {
        Self::parse(BUNDLED_CSV, tree)
    }

    /// Reads a geometry file in the bundled format and checks it against `tree`.
    pub fn load(path: &Path, tree: &ArterialTree) -> Result<Self, AnatomyError> {
        let text = std::fs::read_to_string(path).map_err(|source| AnatomyError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text, tree)
    }

    /// Parses the CSV text and checks it against `tree`: every artery placed once, each
    /// starting where its parent ends (to 1e-3 cm), no chord longer than the artery,
    /// centres between the ends.
    pub fn parse(text: &str, tree: &ArterialTree) -> Result<Self, AnatomyError> {
        let mut rdr = csv::ReaderBuilder::new()
            .comment(Some(b'#'))
            .from_reader(text.as_bytes());
        let n = tree.arteries().len();
        let mut vessels: Vec<Option<VesselPlacement>> = vec![None; n];
        let mut compartments = Vec::new();
        let row_err = |row: usize, what: String| AnatomyError::Row {
            file: "geometry_55.csv".into(),
            row,
            what,
        };
        for (k, rec) in rdr.records().enumerate() {
            let row = k + 1;
            let rec = rec.map_err(|e| row_err(row, e.to_string()))?;
            let get = |i: usize| rec.get(i).unwrap_or("").trim();
            let num = |i: usize| -> Result<f64, AnatomyError> {
                get(i).parse::<f64>().map_err(|_| {
                    row_err(
                        row,
                        format!("column {} = '{}' is not a number", i + 1, get(i)),
                    )
                })
            };
            let centre = [num(9)?, num(10)?, num(11)?];
            match get(0) {
                "artery" => {
                    let idx: usize = get(1)
                        .parse()
                        .map_err(|_| row_err(row, format!("artery index '{}'", get(1))))?;
                    let slot = vessels.get_mut(idx.wrapping_sub(1)).ok_or_else(|| {
                        row_err(row, format!("artery {idx} is not in the tree (1..={n})"))
                    })?;
                    if slot.is_some() {
                        return Err(row_err(row, format!("artery {idx} placed twice")));
                    }
                    *slot = Some(VesselPlacement {
                        start: [num(3)?, num(4)?, num(5)?],
                        end: [num(6)?, num(7)?, num(8)?],
                        centre,
                    });
                }
                "compartment" => compartments.push(Compartment {
                    key: get(1).to_string(),
                    name: get(2).to_string(),
                    centre,
                }),
                other => {
                    return Err(row_err(
                        row,
                        format!("kind '{other}' is not artery or compartment"),
                    ));
                }
            }
        }
        let mut placed = Vec::with_capacity(n);
        for (a, v) in tree.arteries().iter().zip(vessels) {
            let v = v.ok_or_else(|| {
                AnatomyError::Inconsistent(format!(
                    "geometry has no row for artery {} ({})",
                    a.index, a.name
                ))
            })?;
            let c = chord(v.start, v.end);
            if c > a.length * (1.0 + 1e-4) + 1e-3 {
                return Err(AnatomyError::Inconsistent(format!(
                    "artery {} ({}): its ends are {c:.3} cm apart, more than its length {:.3} cm",
                    a.index, a.name, a.length
                )));
            }
            let mid = [
                0.5 * (v.start[0] + v.end[0]),
                0.5 * (v.start[1] + v.end[1]),
                0.5 * (v.start[2] + v.end[2]),
            ];
            if chord(mid, v.centre) > 0.5 * c + 1e-3 {
                return Err(AnatomyError::Inconsistent(format!(
                    "artery {} ({}): centre of mass lies outside the sphere spanned by its ends",
                    a.index, a.name
                )));
            }
            placed.push(v);
        }
        for a in tree.arteries() {
            let expected_start = match a.parent {
                Some(p) => placed[p - 1].end,
                None => [0.0; 3],
            };
            let gap = chord(expected_start, placed[a.index - 1].start);
            if gap > 1e-3 {
                return Err(AnatomyError::Inconsistent(format!(
                    "artery {} ({}) starts {gap:.3} cm away from where its parent ends",
                    a.index, a.name
                )));
            }
        }
        for key in ["lv", "rv", "la", "ra", "pa", "pv"] {
            if !compartments.iter().any(|c| c.key == key) {
                return Err(AnatomyError::Inconsistent(format!(
                    "geometry has no compartment '{key}'"
                )));
            }
        }
        Ok(Self {
            vessels: placed,
            compartments,
        })
    }

    /// Placement of artery `index` (1-based).
    pub fn vessel(&self, index: usize) -> Option<&VesselPlacement> {
        self.vessels.get(index.wrapping_sub(1))
    }

    /// All placements, index order.
    pub fn vessels(&self) -> &[VesselPlacement] {
        &self.vessels
    }

    /// Centre of compartment `key` (`lv`, `rv`, `la`, `ra`, `pa`, `pv`).
    pub fn compartment(&self, key: &str) -> Option<Vec3> {
        self.compartments
            .iter()
            .find(|c| c.key == key)
            .map(|c| c.centre)
    }

    /// All compartments.
    pub fn compartments(&self) -> &[Compartment] {
        &self.compartments
    }
}
