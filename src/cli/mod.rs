//! The subcommands of the `ceslam` binary, one file each.

pub mod run;
