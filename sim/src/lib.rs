//! A deterministic greenhouse simulator: worlds of labelled primitives, an
//! RGB-D camera with realistic sensor noise, a differential-drive robot
//! that can really get stuck, a person who touches plants, scenario files
//! and a runner that drives the whole pipeline through them.
//!
//! Everything is deterministic by seed: the same scenario gives the same
//! frames, the same map and the same report.

pub mod appearance;
pub mod campaign;
pub mod dataset;
pub mod evaluation;
pub mod house;
pub mod oracle;
pub mod person;
pub mod render;
pub mod report;
pub mod robot;
pub mod runner;
pub mod scenario;
pub mod tile_rays;
pub mod world;

use std::path::PathBuf;

pub use appearance::{Appearance, Variety};
pub use render::{CameraRig, Lighting, RenderedFrame, Renderer, SensorNoise};
pub use world::{GroundKind, ObjectSpec, Part, Primitive, RowSpec, World, WorldSpec};

/// What went wrong loading or running a simulation.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A file could not be read.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        message: String,
    },
    /// A file is not valid TOML for its type (the message names the field).
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A value is out of range.
    #[error("{field}: {message}")]
    Invalid {
        /// The field, as a path (`robot.goal`, `rows[2].spacing`).
        field: String,
        /// What is wrong.
        message: String,
    },
    /// The navigator refused a setting or failed.
    #[error(transparent)]
    Navigator(#[from] plantnav::navigator::NavigatorError),
    /// A rendered frame could not be labelled.
    #[error(transparent)]
    Frame(#[from] plantnav::frame::FrameError),
    /// The scene model failed.
    #[error(transparent)]
    Model(#[from] plantnav::scene_model::SceneModelError),
    /// The navigator dropped a simulated frame (a bug: the simulator's frames are well formed).
    #[error("step {step}: the navigator dropped the frame: {reason}")]
    FrameDropped {
        /// The step.
        step: usize,
        /// The navigator's reason.
        reason: String,
    },
}

/// Reads a TOML file of type `T` (a scenario, a world): a regular file of
/// bounded size, with the parser's message (which names the key) cut to a
/// readable length.
pub(crate) fn read_toml<T: serde::de::DeserializeOwned>(path: &std::path::Path) -> Result<T, SimError> {
    use plantnav::input_file::{read_text, short_message};
    let text = read_text(path).map_err(|e| SimError::Io { path: path.into(), message: e.to_string() })?;
    toml::from_str(&text).map_err(|e| SimError::Parse { path: path.into(), message: short_message(&e.to_string()) })
}
