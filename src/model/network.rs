//! The network's weights, read from a weight file against the layers the graph declares, with
//! batch-norm folded into the convolutions.

use std::collections::BTreeMap;

use crate::error::Result;
use crate::model::config::Config;
use crate::model::fold::{fold_conv, fold_deconv};
use crate::model::graph::{self, Layer};
use crate::model::weights::WeightFile;
use crate::ops::node::{missing_layer, HostLayers};
use crate::spec::{BatchNorm, ConvWeights, DeconvWeights};

/// The network's layers with batch-norm folded in, loaded once from a weight file.
pub struct Network {
    pub config: Config,
    pub convs: BTreeMap<String, ConvWeights>,
    pub deconvs: BTreeMap<String, DeconvWeights>,
}

impl Network {
    /// Loads and folds every layer the file's config needs ([`graph::layers`]); fails on
    /// anything missing, misshapen or left over.
    pub fn load(file: &WeightFile) -> Result<Network> {
        let mut net = Network { config: file.config.clone(), convs: BTreeMap::new(), deconvs: BTreeMap::new() };
        for (name, layer) in graph::layers(&file.config)? {
            match layer {
                Layer::Conv { cout, cin, k, bn: true } => {
                    let weight = file.tensor(&format!("{name}.conv.weight"), &conv_shape(cout, cin, k))?;
                    let cw = ConvWeights { cout, cin, k: [k[0].max(1), k[1], k[2]], weight, bias: None };
                    net.convs.insert(name.clone(), fold_conv(&cw, &batchnorm(file, &format!("{name}.bn"), cout as usize)?)?);
                }
                Layer::Conv { cout, cin, k, bn: false } => {
                    let weight = file.tensor(&format!("{name}.weight"), &conv_shape(cout, cin, k))?;
                    let bias = file.tensor(&format!("{name}.bias"), &[cout as usize])?;
                    net.convs.insert(name.clone(), ConvWeights { cout, cin, k: [k[0].max(1), k[1], k[2]], weight, bias: Some(bias) });
                }
                Layer::Deconv { cin, cout } => {
                    let weight = file.tensor(&format!("{name}.conv.weight"), &[cin as usize, cout as usize, 3, 3, 3])?;
                    let dw = DeconvWeights { cin, cout, weight, bias: None };
                    net.deconvs.insert(name.clone(), fold_deconv(&dw, &batchnorm(file, &format!("{name}.bn"), cout as usize)?)?);
                }
            }
        }
        file.finish()?;
        Ok(net)
    }

    /// Parameters of the loaded layers (after folding: biases included).
    pub fn parameter_count(&self) -> usize {
        self.convs.values().map(|c| c.weight.len() + c.bias.as_ref().map_or(0, |b| b.len())).sum::<usize>()
            + self.deconvs.values().map(|c| c.weight.len() + c.bias.as_ref().map_or(0, |b| b.len())).sum::<usize>()
    }
}

impl HostLayers for Network {
    fn conv(&self, layer: &str) -> Result<&ConvWeights> {
        self.convs.get(layer).ok_or_else(|| missing_layer(layer))
    }

    fn deconv(&self, layer: &str) -> Result<&DeconvWeights> {
        self.deconvs.get(layer).ok_or_else(|| missing_layer(layer))
    }
}

/// `<prefix>.{weight, bias, running_mean, running_var}` of `c` channels, checked usable.
fn batchnorm(file: &WeightFile, prefix: &str, c: usize) -> Result<BatchNorm> {
    let bn = BatchNorm {
        weight: file.tensor(&format!("{prefix}.weight"), &[c])?,
        bias: file.tensor(&format!("{prefix}.bias"), &[c])?,
        running_mean: file.tensor(&format!("{prefix}.running_mean"), &[c])?,
        running_var: file.tensor(&format!("{prefix}.running_var"), &[c])?,
        eps: file.config.bn_eps,
    };
    bn.affine().map_err(|e| e.context(format!("'{prefix}'")))?;
    Ok(bn)
}

/// PyTorch's weight shape of a conv: `cout x cin x [KD x] KH x KW`.
fn conv_shape(cout: u32, cin: u32, k: [u32; 3]) -> Vec<usize> {
    let mut s = vec![cout as usize, cin as usize];
    if k[0] > 0 {
        s.push(k[0] as usize);
    }
    s.push(k[1] as usize);
    s.push(k[2] as usize);
    s
}
