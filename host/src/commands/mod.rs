//! Commands that parse their arguments and call the simulator library
//! (`cardiotwin_sim`): the library takes typed options, never clap's.

pub mod sim;
pub mod simulate;
