//! The op library: one file per op, its WGSL in `shaders/` under the same name, its CPU
//! reference in `reference/`.
//!
//! Each op's file declares, in one place, what the rest of the engine needs of it: its
//! kernel constructors, its shader, its self-check runs ([`OpDecl`]) and, for the ops of the
//! network graph, its node type implementing [`GraphOp`] (pack its layer's weights, plan its
//! scratch, record it on the GPU, compute it with the CPU reference). The table below lists
//! the ops once: the GPU executor (`model::gpu`), the CPU executor (`model::cpu`), the
//! start-up self-check and the shader tests read it. Adding an op is its reference, its
//! shader, its file and one line here (docs/architecture.md walks through one).

pub mod check;
pub mod node;

pub mod conv;
pub mod cost_conv;
pub mod cost_volume;
pub mod deconv3d;
pub mod elementwise;
pub mod image;
pub mod median;
pub mod pool;
pub mod regression;
pub mod subpixel;
pub mod warp;

pub use check::Check;
pub use node::{CpuArgs, DeviceLayer, DeviceLayers, GpuArgs, GraphOp, HostLayers, OpDecl, PackArgs, ScratchArgs};

use crate::gpu::Shader;

/// The table: each op's module, and for the ops of the network graph the node kind and type.
/// It defines [`OPS`] (every op's declaration, in order) and [`Kind`] (a graph node's op).
macro_rules! op_table {
    ($( $module:ident $(=> $variant:ident($ty:ty))? ; )*) => {
        /// Every op's declaration, in the table's order (the self-check's order).
        pub static OPS: &[&OpDecl] = &[$( &$module::DECL, )*];

        /// A node of the network graph: its op and the op's parameters.
        #[derive(Clone, Debug)]
        pub enum Kind {
            $($( $variant($ty), )?)*
        }

        impl Kind {
            /// What the executors run.
            pub fn op(&self) -> &dyn GraphOp {
                match self {
                    $($( Kind::$variant(o) => o, )?)*
                }
            }
        }

        $($(
            impl From<$ty> for Kind {
                fn from(o: $ty) -> Kind {
                    Kind::$variant(o)
                }
            }
        )?)*
    };
}

op_table! {
    // an op's module, and for a node of the network graph: => its kind(its node type)
    conv                  => Conv(conv::Conv);
    deconv3d              => Deconv(deconv3d::Deconv);
    cost_volume           => CostVolume(cost_volume::CostVolume);
    cost_conv             => CostConv(cost_conv::CostConv);
    regression            => Regression(regression::Regress);
    warp                  => Warp(warp::Warp);
    pool                  => Pool(pool::Pool);
    elementwise           => Elementwise(elementwise::Elementwise);
    image;
    median;
    subpixel;
}

/// Every shader of the ops (validated in every variant by `tests/shaders.rs`).
pub fn shaders() -> impl Iterator<Item = &'static Shader> {
    OPS.iter().flat_map(|o| o.shaders.iter().copied())
}
