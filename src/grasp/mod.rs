//! Grasping: the paper's procedure (its Fig. 11) and, for simulation, a model
//! of whether the gripper holds an object at a given spring temperature.
//!
//! - [`model`]: jaw force from the SMA spring's temperature, the force an
//!   object needs, the crush limit of fragile objects, and a small catalog like
//!   the paper's Table 3;
//! - [`procedure`]: the procedure itself, driving the control engine (the
//!   daemon's job runner queues and records it).

pub mod model;
pub mod procedure;

pub use model::{GraspModel, GraspObject, ObjectFields, ObjectSpec, Verdict, catalog};
