//! The gateway: everything that runs on one trainer.
//!
//! Pure cores (`behavior`, `control`, `plant`, `safety`) are plain structs with a `step` and no
//! I/O; `hw` is the trainer boundary (the simulated trainer is its first implementation);
//! `rt` owns timing and the per-tick step; `sim` runs that same step faster than real time;
//! `params` holds every number as named, versioned data; `link` is the only module that talks
//! to the network.

pub mod behavior;
pub mod control;
pub mod dsp;
pub mod hw;
pub mod link;
pub mod params;
pub mod plant;
pub mod rt;
pub mod safety;
pub mod sim;
