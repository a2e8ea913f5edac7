//! `DRNET_WINOGRAD=f4` (F(4, 3) along every axis of every Winograd layer: faster, and over the
//! bounds tests/model.rs holds the random-weight golden networks to) on the shipped weights:
//! their outputs stay within the bound the default is held to. A test binary of its own, as
//! the variable is read for the whole process when the weights are packed.

mod common;
use common::*;

#[test]
fn shipped_weights_with_f4_everywhere_stay_within_the_bound() {
    std::env::set_var("DRNET_WINOGRAD", "f4");
    for (name, e) in shipped_weights_gpu_vs_cpu_graph() {
        assert!(e < 1e-5, "DRNET_WINOGRAD=f4, shipped weights, GPU vs CPU graph, {name}: relative L2 {e:.3e}");
    }
}
