//! grip-planner
