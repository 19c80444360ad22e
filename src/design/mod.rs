//! Design work on the models (pure): the paper's figures, the calibration to them, and the
//! design studies (sweeps and optimisation).

pub mod calibrate;
pub mod paper;
pub mod study;
