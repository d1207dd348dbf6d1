//! grip-estimator
