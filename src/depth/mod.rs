//! DepthColNet: a DINOv2-style ViT encoder and the Depth Anything V2 DPT decoder
//! (Yang et al. 2024), with the paper's bottleneck adapters and CDEB, in burn.
//!
//! Parameter paths mirror the official checkpoints (`pretrained.*`,
//! `depth_head.*`), so [`weights`] maps Depth Anything V2 safetensors (official
//! or Hugging Face key names) one to one. Everything here is deterministic given a
//! seed and runs on the calling thread.

pub mod adapter;
pub mod cdeb;
pub mod colormap;
pub mod config;
pub mod dataset;
pub mod dpt;
pub mod engine;
pub mod error;
pub mod init;
pub mod loss;
pub mod metrics;
pub mod model;
pub mod npy;
pub mod paths;
pub mod predict;
pub mod resize;
pub mod target_metrics;
pub mod train;
pub mod train_config;
pub mod vit;
pub mod weights;

pub use config::{DepthModelConfig, OutputKind, PosResize};
pub use error::DepthError;
pub use model::DepthAnything;
pub use predict::DepthModel;
