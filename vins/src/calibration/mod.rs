//! Camera calibration (placeholder during development).
