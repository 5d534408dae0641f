//! The gateway: everything that runs on one trainer.
//!
//! Pure cores (`behavior`, `control`, `plant`, `safety`) are plain structs with a `step` and no
//! I/O; `rt` owns timing; `link` is the only module that talks to the network.

pub mod link;
