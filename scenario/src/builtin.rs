//! The scenario files shipped with cotransport, compiled in, so `cotransport run` works from
//! any directory and a name like `paper-circle` can stand for `scenarios/paper-circle.toml`.

/// `(name, text)` of every shipped scenario.
pub const SCENARIOS: &[(&str, &str)] = &[
    ("paper-trapezoid", include_str!("../../scenarios/paper-trapezoid.toml")),
    ("paper-circle", include_str!("../../scenarios/paper-circle.toml")),
    ("paper-trapezoid-async-0.4", include_str!("../../scenarios/paper-trapezoid-async-0.4.toml")),
    ("paper-trapezoid-async-1.0", include_str!("../../scenarios/paper-trapezoid-async-1.0.toml")),
    ("paper-circle-async-0.4", include_str!("../../scenarios/paper-circle-async-0.4.toml")),
    ("paper-circle-async-1.0", include_str!("../../scenarios/paper-circle-async-1.0.toml")),
    ("dual-arm", include_str!("../../scenarios/dual-arm.toml")),
    ("dual-arm-async", include_str!("../../scenarios/dual-arm-async.toml")),
    ("identify", include_str!("../../scenarios/identify.toml")),
    ("identify-rigid", include_str!("../../scenarios/identify-rigid.toml")),
];

/// The shipped scenario called `name`.
pub fn get(name: &str) -> Option<&'static str> {
    SCENARIOS.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}
