//! The command layer: each file holds one command's (or one command group's) clap
//! arguments and the thin function that turns them into the library's options and
//! prints the result. The work itself lives in the library modules (`dataset`, `npe`,
//! `eval`, `export`, `infer`, and the simulator crate).

pub mod dataset;
pub mod evaluate;
pub mod export;
pub mod infer;
pub mod preprocess;
pub mod quality;
pub mod reproduce;
pub mod sim;
pub mod simulate;
pub mod train;
