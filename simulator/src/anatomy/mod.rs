//! Anatomy of the paper's model: the 55-artery tree (`simulator/data/network55/`) and its 3D
//! geometry, loaded, validated, and turned into a 1D [`NetworkSpec`](crate::sim::network::NetworkSpec).
//!
//! - [`tree`]: vessels, topology, terminal Windkessels, venous drainage region.
//! - [`geometry`]: start/end/centre of each artery and centres of the heart chambers and
//!   pulmonary compartments (the BCG's lever arms).

pub mod geometry;
pub mod tree;

pub use geometry::{Compartment, Geometry};
pub use tree::{ArterialTree, Artery, BodyRegion};

use thiserror::Error;

/// Errors reading or validating the anatomy data.
#[derive(Debug, Error)]
pub enum AnatomyError {
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// A row or field is malformed.
    #[error("{file}, row {row}: {what}")]
    Row {
        /// The file (name only).
        file: String,
        /// 1-based data row.
        row: usize,
        /// What is wrong.
        what: String,
    },
    /// The data are inconsistent (topology, geometry).
    #[error("{0}")]
    Inconsistent(String),
}
