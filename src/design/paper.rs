//! The figures the paper reports (Sect. 3), against which the models are calibrated and compared.

/// The four launch figures of the paper's Sect. 3 for one model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperFigures {
    pub launch_velocity_mps: f64,
    pub max_overload_g: f64,
    pub launch_distance_m: f64,
    pub launch_time_s: f64,
}

/// The approximate (Lagrange) model.
pub const TWIN: PaperFigures = PaperFigures {
    launch_velocity_mps: 27.01,
    max_overload_g: 18.21,
    launch_distance_m: 3.35,
    launch_time_s: 0.22,
};

/// The MSC ADAMS multi-body model.
pub const PLANT: PaperFigures = PaperFigures {
    launch_velocity_mps: 27.1,
    max_overload_g: 18.08,
    launch_distance_m: 3.32,
    launch_time_s: 0.218,
};

/// Relative tolerances the reproduction must meet: velocity, overload, distance, time.
pub const TOLERANCE: PaperFigures = PaperFigures {
    launch_velocity_mps: 0.005,
    max_overload_g: 0.01,
    launch_distance_m: 0.01,
    launch_time_s: 0.02,
};

/// Table 5 of the paper (original design): maximum acceleration, acceleration time, fluctuation.
pub const TABLE5_ORIGINAL: (f64, f64, f64) = (181.2, 0.221, 117.5);
