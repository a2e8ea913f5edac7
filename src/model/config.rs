//! The model configuration, stored as JSON in the weight file's metadata (key `config`).
//! Field for field the `StereoDRNetConfig` of `weights-tools/drnet_tools/stereodrnet.py`.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The largest `pad_multiple` a config may ask for (the network needs a multiple of 8; more
/// only pads inputs with more copied rows).
pub const MAX_PAD_MULTIPLE: u32 = 1024;
/// The largest `maxdisp` a config may ask for (the cost volume has maxdisp / 4 planes, and
/// the 3D texture limit of GPUs is 2048 or more layers).
pub const MAX_MAXDISP: u32 = 4096;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Maximum disparity N (a multiple of 8); the cost volume has N / 4 planes.
    pub maxdisp: u32,
    /// Whether the refinement network (and the occlusion output) is present.
    pub refinement: bool,
    /// "vortex" (the paper's) or "pyramid" (PSMNet's, the paper's ablation).
    pub pooling: String,
    /// Res blocks of the 32-, 64- and 128-channel feature stages (paper: 3, 15, 6).
    pub feature_blocks: Vec<u32>,
    /// Dilation 2 on the last half of the 128-channel blocks (as PSMNet).
    pub dilate_last_128: bool,
    /// Dilations of the parallel convs of each cost-filtering block (paper: 1, 2, 4).
    pub filter_dilations: Vec<u32>,
    /// Dilations of the refinement's res blocks (paper: 1, 2, 4, 8, 1, 1).
    pub refine_dilations: Vec<u32>,
    pub bn_eps: f32,
    /// Inputs are padded (bottom/right, edge-replicated) to a multiple of this.
    pub pad_multiple: u32,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            maxdisp: 192,
            refinement: true,
            pooling: "vortex".into(),
            feature_blocks: vec![3, 15, 6],
            dilate_last_128: true,
            filter_dilations: vec![1, 2, 4],
            refine_dilations: vec![1, 2, 4, 8, 1, 1],
            bn_eps: 1e-5,
            pad_multiple: 32,
        }
    }
}

impl Config {
    pub fn from_json(s: &str) -> Result<Config> {
        let c: Config = serde_json::from_str(s).map_err(|e| Error::Weights(format!("config metadata: {e}")))?;
        c.validate()?;
        Ok(c)
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap()
    }

    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Weights(format!("config: {m}")));
        if self.maxdisp == 0 || !self.maxdisp.is_multiple_of(8) {
            return bad(format!("maxdisp must be a positive multiple of 8, got {}", self.maxdisp));
        }
        if self.pooling != "vortex" {
            return bad(format!(
                "pooling '{}' is not supported by the engine (only the paper's 'vortex'); \
                 the PyTorch reference runs it",
                self.pooling
            ));
        }
        if self.feature_blocks.len() != 3 || self.feature_blocks[1] == 0 || self.feature_blocks[2] == 0 {
            return bad(format!("feature_blocks must be 3 counts, the last two >= 1, got {:?}", self.feature_blocks));
        }
        if self.filter_dilations.is_empty() || self.filter_dilations.len() > 3 || self.filter_dilations.contains(&0) {
            return bad(format!("filter_dilations must be 1 to 3 positive values, got {:?}", self.filter_dilations));
        }
        if self.refine_dilations.contains(&0) {
            return bad("refine_dilations must be positive".into());
        }
        if self.pad_multiple == 0 || !self.pad_multiple.is_multiple_of(8) || self.pad_multiple > MAX_PAD_MULTIPLE {
            return bad(format!("pad_multiple must be a multiple of 8 from 8 to {MAX_PAD_MULTIPLE}, got {}", self.pad_multiple));
        }
        if self.maxdisp > MAX_MAXDISP {
            return bad(format!("maxdisp must be at most {MAX_MAXDISP}, got {}", self.maxdisp));
        }
        if !(self.bn_eps > 0.0 && self.bn_eps.is_finite()) {
            return bad(format!("bn_eps must be positive, got {}", self.bn_eps));
        }
        Ok(())
    }

    /// Dilation of each 128-channel feature block (the last `n / 2` are dilated).
    pub fn dilations_128(&self) -> Vec<u32> {
        let n = self.feature_blocks[2] as usize;
        let k = if self.dilate_last_128 { n / 2 } else { 0 };
        (0..n).map(|i| if i >= n - k { 2 } else { 1 }).collect()
    }

    /// The padded size the network runs at for an `h x w` input.
    pub fn padded(&self, h: u32, w: u32) -> (u32, u32) {
        (h.next_multiple_of(self.pad_multiple), w.next_multiple_of(self.pad_multiple))
    }
}
