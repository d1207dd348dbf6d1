//! grip-registry
