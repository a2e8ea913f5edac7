//! The StereoDRNet model: config and weight file, the graph (read it beside the paper's
//! tables), the memory plan, and the two executors (GPU kernels, CPU references).

pub mod config;
pub mod cpu;
pub mod fold;
pub mod gpu;
pub mod graph;
pub mod network;
pub mod plan;
pub mod profile;
pub mod weights;

pub use config::Config;
pub use graph::{Graph, GraphOptions, GraphOutput};
pub use network::Network;
pub use weights::WeightFile;
