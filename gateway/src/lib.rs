//! The gateway: everything that runs on one trainer.
//!
//! Pure cores (`behavior`, `control`, `plant`, `safety`) are plain structs with a `step` and no
//! I/O; `hw` is the trainer boundary (the simulated trainer, and the research's hardware: the
//! C620 over CAN and the sensor board over serial, with their virtual stand-ins);
//! `rt` owns timing and the per-tick step; `sim` runs that same step faster than real time;
//! `benchtop` reproduces the seed's bench tests on the simulated trainers;
//! `record` turns a finished trial into the wire's terms (trace, summary, technique) for both
//! `sim` and `link`; `params` holds every number as named, versioned data; `link` is the only
//! module that talks to the network.
//!
//! The surface (what `main.rs`, the benches and the tests use) is the public modules below;
//! inside them only the items those callers need are `pub`, the rest is crate-private.
//! `safety` is internal. Unsafe code is denied except in `rt`'s OS clock and priority calls.

#![deny(unsafe_code)]
#![warn(unreachable_pub)]

pub mod behavior;
pub mod benchtop;
pub mod control;
pub mod hw;
pub mod link;
mod os;
pub mod params;
pub mod plant;
pub mod record;
pub mod rt;
mod safety;
pub mod sim;
