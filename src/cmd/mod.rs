//! One module per subcommand.

pub mod bench;
pub mod formation;
pub mod region;
