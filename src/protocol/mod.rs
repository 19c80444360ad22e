//! The CAN contract between launcher and bench (pure).

pub mod permit;
