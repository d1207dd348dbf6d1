//! # grip-fe: the function encoder
//!
//! A terrain's dynamics are a linear combination of k learned neural-ODE
//! basis functions (Ward et al., "Zero to Autonomy in Real-Time: Online
//! Adaptation of Dynamics in Unstructured Environments"; Ingebrand et al.,
//! "Zero-Shot Transfer of Neural ODEs"):
//!
//! ```text
//! x_{t+1} = x_t + RK4_0(x_t, u_t, dt) + sum_{j=1..k} alpha_j RK4_j(x_t, u_t, dt)
//! ```
//!
//! where RK4_j integrates basis g_j alone over dt with the control held and
//! RK4_0 is the optional average function. Because the prediction is linear
//! in alpha, every transition is a linear measurement
//! `y = x_{t+1} - x_t - RK4_0 = Phi alpha + e` with `Phi = [RK4_1 .. RK4_k]`
//! (n x k): [`lstsq`] fits alpha in batch, `grip-rls` online.
//!
//! This crate does no I/O besides reading and writing checkpoints, no
//! logging and no threading: plain structs and functions.
//!
//! - [`model`]: architecture, normalisation, weights; scalar reference code.
//! - [`phi`]: fast single-sample Phi and prediction (AVX2+FMA when present).
//! - [`Isa`]: the instruction-set paths, chosen at run time or forced.
//! - [`batch`]: GEMM-batched prediction over many states.
//! - [`dense512`]: the batched dense layer in AVX-512, bias and activation fused.
//! - [`lanes`]: the whole batched prediction with rows in the vector lanes,
//!   one kernel for AVX-512, AVX2 + FMA and portable Rust ([`Isa`]).
//! - [`lstsq`]: `(G + lambda I)^-1 F`.
//! - [`checkpoint`]: safetensors + manifest, model id.

#![warn(missing_docs)]

pub mod activation;
pub mod batch;
pub mod checkpoint;
pub mod dense512;
mod error;
mod kernel;
pub mod lanes;
pub mod lstsq;
pub mod model;
pub mod phi;

pub use activation::Activation;
pub use batch::{BatchKernel, BatchWorkspace};
pub use checkpoint::{write_atomic, Checkpoint, Manifest};
pub use error::ModelError;
pub use grip_proto::ModelId;
pub use kernel::Isa;
pub use lanes::TanhForm;
pub use lstsq::{least_squares, NormalEquations};
pub use model::{Architecture, Integrator, Layer, Mlp, Model, ModelKind, Normalization, Tableau};
pub use phi::PhiWorkspace;
