//! grip-plant
