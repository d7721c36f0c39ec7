//! The example's models and its fake robot's parts, shared by its two programs: `own-plant`
//! (the plant program, src/main.rs) and `fake-robot` (src/bin/fake-robot.rs).

pub mod compliant;
pub mod driver;
pub mod wire;
