//! StereoDRNet as a graph of the op library's kernels, built from the config, written to be
//! read beside the paper's tables ("Full StereoDRNet architecture", "Refinement network";
//! row numbers in the comments and node names). The decisions the paper leaves open are
//! those of `weights-tools/drnet_tools/stereodrnet.py` ("Readings of the paper", R1-R20).
//!
//! The graph holds no device state: tensors are ids with shapes, nodes name an op of the op
//! table ([`Kind`]: the op and its parameters) and their input/output channel slices.
//! `model::gpu` runs it with the WGSL kernels after planning memory; `model::cpu` runs it with
//! the CPU references, so any difference can be traced layer by layer.

use std::collections::BTreeMap;

use crate::error::{Error, Result};
use crate::model::config::Config;
use crate::ops::conv::{Conv, Role};
use crate::ops::cost_conv::CostConv;
use crate::ops::cost_volume::CostVolume;
use crate::ops::deconv3d::Deconv;
use crate::ops::elementwise::Elementwise;
use crate::ops::pool::Pool;
use crate::ops::regression::Regress;
use crate::ops::warp::Warp;
pub use crate::ops::Kind;
use crate::spec::{ConvSpec, Regression, Shape};

pub type Tid = usize;

/// Channels `c0 .. c0 + c` of tensor `t`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Slice {
    pub t: Tid,
    pub c0: u32,
    pub c: u32,
}

/// The refinement network's stage name (the convolutions after the disparity regression).
pub const REFINEMENT: &str = "refinement";

/// The layer-name prefix of the feature extractor's 128-channel residual blocks (rows 23-28).
pub const FEATURES_128: &str = "feature.stage128.";

#[derive(Clone, Debug)]
pub struct Node {
    /// The table row(s) and module name, e.g. "row 34 pool.conv34".
    pub name: String,
    /// Stage for timing tables.
    pub stage: &'static str,
    pub kind: Kind,
    pub inputs: Vec<Slice>,
    pub outputs: Vec<Slice>,
}

#[derive(Clone, Debug)]
pub struct TensorInfo {
    pub name: String,
    pub shape: Shape,
}

/// A layer's weights as the graph needs them (the weight file is read against these).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layer {
    /// `<name>.conv` (no bias) + `<name>.bn` when `bn`, else `<name>.weight` + `<name>.bias`;
    /// `k` = (KD, KH, KW), KD = 0 for a 2D conv.
    Conv { cout: u32, cin: u32, k: [u32; 3], bn: bool },
    /// `<name>.conv` (ConvTranspose3d k3 s2) + `<name>.bn`.
    Deconv { cin: u32, cout: u32 },
}

/// The graph's named results.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum GraphOutput {
    /// The regressed disparity of head k (2 channels: left, right view).
    Disp1,
    Disp2,
    Disp3,
    /// The refinement's left disparity (1 channel).
    DispRefined,
    /// The refinement's occlusion probability (1 channel).
    Occlusion,
    /// With `confidence`: the confidence of head 3's disparity (2 channels: left, right view;
    /// [`crate::spec::CONFIDENCE_RADIUS`]).
    Confidence,
    /// With `intermediates`: the features (row 35), the cost volume (row 36), the head costs.
    FeaturesLeft,
    FeaturesRight,
    CostVolume,
    Cost1,
    Cost2,
    Cost3,
}

impl GraphOutput {
    pub const ALL: [GraphOutput; 12] = [
        GraphOutput::Disp1,
        GraphOutput::Disp2,
        GraphOutput::Disp3,
        GraphOutput::DispRefined,
        GraphOutput::Occlusion,
        GraphOutput::Confidence,
        GraphOutput::FeaturesLeft,
        GraphOutput::FeaturesRight,
        GraphOutput::CostVolume,
        GraphOutput::Cost1,
        GraphOutput::Cost2,
        GraphOutput::Cost3,
    ];

    /// The name PyTorch's reference and the golden files use.
    pub fn name(self) -> &'static str {
        match self {
            GraphOutput::Disp1 => "disp1",
            GraphOutput::Disp2 => "disp2",
            GraphOutput::Disp3 => "disp3",
            GraphOutput::DispRefined => "disp_refined",
            GraphOutput::Occlusion => "occlusion",
            GraphOutput::Confidence => "confidence",
            GraphOutput::FeaturesLeft => "features_left",
            GraphOutput::FeaturesRight => "features_right",
            GraphOutput::CostVolume => "cost_volume",
            GraphOutput::Cost1 => "cost1",
            GraphOutput::Cost2 => "cost2",
            GraphOutput::Cost3 => "cost3",
        }
    }

    pub fn from_name(name: &str) -> Option<GraphOutput> {
        GraphOutput::ALL.into_iter().find(|o| o.name() == name)
    }

    /// The disparity of head `k` (1-3).
    fn disp(k: u32) -> GraphOutput {
        [GraphOutput::Disp1, GraphOutput::Disp2, GraphOutput::Disp3][k as usize - 1]
    }

    fn cost(k: u32) -> GraphOutput {
        [GraphOutput::Cost1, GraphOutput::Cost2, GraphOutput::Cost3][k as usize - 1]
    }
}

impl std::fmt::Display for GraphOutput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What a graph computes beyond the final outputs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct GraphOptions {
    /// Also run heads 1 and 2 and regress d1 and d2 (the paper's training outputs).
    pub all_heads: bool,
    /// Keep features, cost volume and the head outputs as readable outputs (parity tests).
    pub intermediates: bool,
    /// Which disparities the regressions (rows 63-64) average over.
    pub regression: Regression,
    /// Also give the confidence of head 3's disparity ([`GraphOutput::Confidence`]).
    pub confidence: bool,
}

pub struct Graph {
    pub tensors: Vec<TensorInfo>,
    pub nodes: Vec<Node>,
    /// Network inputs: normalised, padded left and right images (3 ch).
    pub left: Tid,
    pub right: Tid,
    /// The results the options ask for.
    pub outputs: BTreeMap<GraphOutput, Tid>,
    /// The weights the nodes read, by layer name, in the order the graph first reads them.
    pub layers: Vec<(String, Layer)>,
    /// Padded size the graph runs at.
    pub height: u32,
    pub width: u32,
}

impl Graph {
    pub fn shape(&self, t: Tid) -> Shape {
        self.tensors[t].shape
    }
    pub fn output(&self, name: GraphOutput) -> Option<Tid> {
        self.outputs.get(&name).copied()
    }
}

struct Builder {
    g: Graph,
    config: Config,
    regression: Regression,
    stage: &'static str,
}

fn all(t: Tid, s: Shape) -> Slice {
    Slice { t, c0: 0, c: s.c }
}

impl Builder {
    fn tensor(&mut self, name: &str, shape: Shape) -> Slice {
        self.g.tensors.push(TensorInfo { name: name.to_string(), shape });
        all(self.g.tensors.len() - 1, shape)
    }

    fn shape(&self, s: Slice) -> Shape {
        self.g.tensors[s.t].shape.with_c(s.c)
    }

    fn node(&mut self, name: String, kind: impl Into<Kind>, inputs: Vec<Slice>, outputs: Vec<Slice>) {
        self.g.nodes.push(Node { name, stage: self.stage, kind: kind.into(), inputs, outputs });
    }

    /// Declares the weights of `layer`; a layer read twice (the two views share the feature
    /// extractor) must be read with the same shape.
    fn layer(&mut self, name: &str, layer: Layer) -> Result<()> {
        match self.g.layers.iter().find(|(n, _)| n == name) {
            Some((_, old)) if *old != layer => Err(Error::Weights(format!("layer '{name}' declared as {old:?} and {layer:?} (graph bug)"))),
            Some(_) => Ok(()),
            None => {
                self.g.layers.push((name.to_string(), layer));
                Ok(())
            }
        }
    }

    /// Conv (+ folded BN) of `x` into `out`: the general form every conv row uses.
    /// `k` = (KD, KH, KW) with KD = 0 for 2D; `residual` is added before the ReLU.
    #[allow(clippy::too_many_arguments)]
    fn conv_into(
        &mut self,
        row: &str,
        layer: &str,
        x: Slice,
        out: Slice,
        k: [u32; 3],
        spec: ConvSpec,
        bn: bool,
        residual: Option<Slice>,
    ) -> Result<()> {
        self.layer(layer, Layer::Conv { cout: out.c, cin: x.c, k, bn })?;
        let mut inputs = vec![x];
        inputs.extend(residual);
        // where the layer sits, for the choice of its algorithm: after the regression (its
        // error adds to the outputs directly), the 128-channel feature blocks, or before it
        let role = if self.stage == REFINEMENT {
            Role::AfterRegression
        } else if layer.starts_with(FEATURES_128) {
            Role::Features128
        } else {
            Role::BeforeRegression
        };
        self.node(format!("{row} {layer}"), Conv { layer: layer.to_string(), spec, role }, inputs, vec![out]);
        Ok(())
    }

    /// 2D conv + BN (+ ReLU) with "same" padding; a new output tensor.
    #[allow(clippy::too_many_arguments)]
    fn conv2d(&mut self, row: &str, layer: &str, x: Slice, cout: u32, k: u32, stride: u32, dil: u32, relu: bool, residual: Option<Slice>) -> Result<Slice> {
        let spec = ConvSpec::d2(k, stride, dil, relu);
        let so = spec.out_shape(self.shape(x), cout, [1, k, k])?;
        let out = self.tensor(layer, so);
        self.conv_into(row, layer, x, out, [0, k, k], spec, true, residual)?;
        Ok(out)
    }

    /// 3x3x3 conv + BN + ReLU; `skip` added after BN, before the ReLU (rows 48, 56).
    fn conv3d(&mut self, row: &str, layer: &str, x: Slice, stride: u32, dil: u32, skip: Option<Slice>) -> Result<Slice> {
        let spec = ConvSpec::d3(3, stride, dil, true);
        let so = spec.out_shape(self.shape(x), 32, [3, 3, 3])?;
        let out = self.tensor(layer, so);
        self.conv_into(row, layer, x, out, [3, 3, 3], spec, true, skip)?;
        Ok(out)
    }

    /// PSMNet BasicBlock (R5): conv-BN-ReLU, conv-BN, + shortcut, no ReLU after the add.
    fn res_block(&mut self, row: &str, name: &str, x: Slice, cout: u32, dil: u32) -> Result<Slice> {
        let shortcut = if x.c != cout {
            self.conv2d(row, &format!("{name}.downsample"), x, cout, 1, 1, 1, false, None)?
        } else {
            x
        };
        let y = self.conv2d(row, &format!("{name}.conv1"), x, cout, 3, 1, dil, true, None)?;
        self.conv2d(row, &format!("{name}.conv2"), y, cout, 3, 1, dil, false, Some(shortcut))
    }

    /// Rows 2-35 on one image: features at H/4 x W/4 x 32.
    fn features(&mut self, img: Slice, side: &str) -> Result<Slice> {
        let cfg = self.config.clone();
        let [n32, n64, _] = [cfg.feature_blocks[0], cfg.feature_blocks[1], cfg.feature_blocks[2]];
        self.stage = "feature extraction";
        let mut x = self.conv2d("row 2", "feature.conv2", img, 32, 3, 2, 1, true, None)?;
        x = self.conv2d("row 3", "feature.conv3", x, 32, 3, 1, 1, true, None)?;
        x = self.conv2d("row 4", "feature.conv4", x, 32, 3, 1, 1, true, None)?;
        for i in 0..n32 {
            x = self.res_block("rows 5-7", &format!("feature.stage32.{i}"), x, 32, 1)?;
        }
        x = self.conv2d("row 8", "feature.conv8", x, 32, 3, 2, 1, true, None)?;
        // row 33 concatenates [22, 28, 29, 30, 31, 32]: rows 22 and 28 are written straight
        // into their slices of the 704-channel tensor
        let s4 = self.shape(x);
        let cat = self.tensor(&format!("row 33 concat ({side})"), Shape::map(64 + 5 * 128, s4.h, s4.w));
        let slot = |c0: u32, c: u32| Slice { t: cat.t, c0, c };
        for i in 0..n64 {
            let name = format!("feature.stage64.{i}");
            x = if i + 1 == n64 {
                self.res_block_into("rows 9-22", &name, x, slot(0, 64), 1)?
            } else {
                self.res_block("rows 9-22", &name, x, 64, 1)?
            };
        }
        let dil128 = cfg.dilations_128();
        for (i, d) in dil128.iter().enumerate() {
            let name = format!("{FEATURES_128}{i}");
            x = if i + 1 == dil128.len() {
                self.res_block_into("rows 23-28", &name, x, slot(64, 128), *d)?
            } else {
                self.res_block("rows 23-28", &name, x, 128, *d)?
            };
        }
        let x28 = slot(64, 128);
        self.stage = "spatial pooling";
        // row 29: global average pool of 28, broadcast back
        self.node("row 29 global avg pool".into(), Pool::Global, vec![x28], vec![slot(192, 128)]);
        // rows 30-32: avg pool k x k of 28, then 3x3 conv with dilation k
        for (i, k) in [3u32, 5, 15].into_iter().enumerate() {
            let pooled = self.tensor(&format!("avg pool {k}"), self.shape(x28));
            self.node(format!("row {} avg pool {k}x{k}", 30 + i), Pool::Avg { k }, vec![x28], vec![pooled]);
            let spec = ConvSpec::d2(3, 1, k, true);
            self.conv_into(&format!("row {}", 30 + i), &format!("pool.branch{k}"), pooled, slot(320 + 128 * i as u32, 128), [0, 3, 3], spec, true, None)?;
        }
        // row 34: 3x3 conv 704 -> 128; row 35: 1x1 conv 128 -> 32, bias, no BN, no ReLU
        let y = self.conv2d("row 34", "pool.conv34", cat, 128, 3, 1, 1, true, None)?;
        let f = self.tensor(&format!("features ({side})"), self.shape(y).with_c(32));
        self.conv_into("row 35", "pool.conv35", y, f, [0, 1, 1], ConvSpec::d2(1, 1, 1, false), false, None)?;
        Ok(f)
    }

    /// A res block whose result lands in `out` (a slice of a concat tensor).
    fn res_block_into(&mut self, row: &str, name: &str, x: Slice, out: Slice, dil: u32) -> Result<Slice> {
        let shortcut = if x.c != out.c {
            self.conv2d(row, &format!("{name}.downsample"), x, out.c, 1, 1, 1, false, None)?
        } else {
            x
        };
        let y = self.conv2d(row, &format!("{name}.conv1"), x, out.c, 3, 1, dil, true, None)?;
        let spec = ConvSpec::d2(3, 1, dil, false);
        self.conv_into(row, &format!("{name}.conv2"), y, out, [0, 3, 3], spec, true, Some(shortcut))?;
        Ok(out)
    }

    /// One dilated residual cost-filtering block (rows 39-45, 47-53, 55-61).
    /// Returns (deconv output at D/4, the "+ skip" row at D/8). With `add` the deconv output
    /// comes with `add` already added (its head's input: rows 46, 54, 62).
    fn filter_block(&mut self, k: u32, x: Slice, skip: Option<Slice>, add: Option<Slice>) -> Result<(Slice, Slice)> {
        let base = 39 + 8 * (k - 1);
        let p = format!("filter.block{k}");
        self.stage = ["cost filtering block 1", "cost filtering block 2", "cost filtering block 3"][k as usize - 1];
        let down = self.conv3d(&format!("row {base}"), &format!("{p}.conv{base}"), x, 2, 1, None)?;
        let mid = self.conv3d(&format!("row {}", base + 1), &format!("{p}.conv{}", base + 1), down, 1, 1, skip)?;
        // block 1: the dilated convs read row 39 (row 40 only feeds row 48); blocks 2, 3:
        // they read the "+ skip" row (48, 56)
        let src = if skip.is_none() { down } else { mid };
        let dils = self.config.filter_dilations.clone();
        let s8 = self.shape(src);
        let cat = self.tensor(&format!("{p} concat"), s8.with_c(32 * dils.len() as u32));
        for (i, d) in dils.iter().enumerate() {
            let row = base + 2 + i as u32;
            let out = Slice { t: cat.t, c0: 32 * i as u32, c: 32 };
            self.conv_into(&format!("row {row}"), &format!("{p}.conv{row}"), src, out, [3, 3, 3], ConvSpec::d3(3, 1, *d, true), true, None)?;
        }
        let fused = self.conv3d(&format!("row {}", base + 5), &format!("{p}.conv{}", base + 5), cat, 1, 1, None)?;
        let layer = format!("{p}.deconv{}", base + 6);
        self.layer(&layer, Layer::Deconv { cin: 32, cout: 32 })?;
        let sf = self.shape(fused);
        let shape = Shape::new(32, 2 * sf.d, 2 * sf.h, 2 * sf.w);
        let row = base + 6;
        let (up, name) = match add {
            Some(_) => (self.tensor(&format!("row {} input", row + 1), shape), format!("row {row} {layer} + row 38 (row {})", row + 1)),
            None => (self.tensor(&layer, shape), format!("row {row} {layer}")),
        };
        let mut inputs = vec![fused];
        inputs.extend(add);
        self.node(name, Deconv { layer }, inputs, vec![up]);
        Ok((up, mid))
    }

    /// deconv_k + row 38 (rows 46, 54), where the deconv output also feeds the next block.
    fn add_row38(&mut self, k: u32, y: Slice, x38: Slice) -> Slice {
        let row = 46 + 8 * (k - 1);
        let sum = self.tensor(&format!("row {row} input"), self.shape(y));
        self.node(format!("row {row} add (deconv + row 38)"), Elementwise::Add, vec![y, x38], vec![sum]);
        sum
    }

    /// Pred_k = head_k(deconv_k + row 38) (rows 46, 54, 62) from that sum, 2 channels at D/4.
    fn head(&mut self, k: u32, sum: Slice) -> Result<Slice> {
        let row = 46 + 8 * (k - 1);
        let out = self.tensor(&format!("cost{k}"), self.shape(sum).with_c(2));
        self.conv_into(&format!("row {row}"), &format!("filter.head{k}"), sum, out, [3, 3, 3], ConvSpec::d3(3, 1, 1, false), false, None)?;
        Ok(out)
    }

    /// Rows 63-64: disparity of both views at full (padded) resolution, and with `confidence`
    /// each answer's confidence.
    fn regression(&mut self, k: u32, cost: Slice, confidence: bool) -> (Slice, Option<Slice>) {
        let (h, w, maxdisp, how) = (self.g.height, self.g.width, self.config.maxdisp, self.regression);
        self.stage = "regression";
        let d = self.tensor(&format!("disp{k}"), Shape::map(2, h, w));
        let conf = confidence.then(|| self.tensor(&format!("confidence{k}"), Shape::map(2, h, w)));
        let outputs = std::iter::once(d).chain(conf).collect();
        self.node(format!("rows 63-64 regression d{k}"), Regress { maxdisp, how, confidence }, vec![cost], outputs);
        (d, conf)
    }

    /// The refinement network (Table "Refinement network"), full resolution.
    fn refinement(&mut self, il: Slice, ir: Slice, d3: Slice) -> Result<(Slice, Slice)> {
        self.stage = REFINEMENT;
        let (h, w) = (self.g.height, self.g.width);
        let dl = Slice { t: d3.t, c0: 0, c: 1 };
        let dr = Slice { t: d3.t, c0: 1, c: 1 };
        // rows 1-2: Ep = |W(IR, DL) - IL|, concat IL
        let warped = self.tensor("W(IR, DL)", Shape::map(3, h, w));
        self.node("row 1 warp IR by DL".into(), Warp, vec![ir, dl], vec![warped]);
        let ep = self.tensor("Ep", Shape::map(3, h, w));
        self.node("row 1 Ep = |W(IR,DL) - IL|".into(), Elementwise::AbsDiff, vec![warped, il], vec![ep]);
        let row2 = self.tensor("row 2 concat", Shape::map(6, h, w));
        self.node("row 2 concat Ep, IL".into(), Elementwise::Concat, vec![ep, il], vec![row2]);
        // rows 3-4: Eg = |W(DR, DL) - DL|, concat DL
        let wdr = self.tensor("W(DR, DL)", Shape::map(1, h, w));
        self.node("row 3 warp DR by DL".into(), Warp, vec![dr, dl], vec![wdr]);
        let eg = self.tensor("Eg", Shape::map(1, h, w));
        self.node("row 3 Eg = |W(DR,DL) - DL|".into(), Elementwise::AbsDiff, vec![wdr, dl], vec![eg]);
        let row4 = self.tensor("row 4 concat", Shape::map(2, h, w));
        self.node("row 4 concat Eg, DL".into(), Elementwise::Concat, vec![eg, dl], vec![row4]);
        // rows 5-7: two 3x3 convs to 16 features, written into the halves of row 7
        let row7 = self.tensor("row 7 concat", Shape::map(32, h, w));
        let spec = ConvSpec::d2(3, 1, 1, true);
        self.conv_into("row 5", "refine.photo", row2, Slice { t: row7.t, c0: 0, c: 16 }, [0, 3, 3], spec, true, None)?;
        self.conv_into("row 6", "refine.geo", row4, Slice { t: row7.t, c0: 16, c: 16 }, [0, 3, 3], spec, true, None)?;
        // rows 8-13: six res blocks, dilations 1, 2, 4, 8, 1, 1
        let mut x = row7;
        for (i, d) in self.config.refine_dilations.clone().iter().enumerate() {
            x = self.res_block("rows 8-13", &format!("refine.blocks.{i}"), x, 32, *d)?;
        }
        // row 14: 3x3 conv to 2 features (R, occlusion logit); rows 15-16
        let y = self.tensor("row 14", Shape::map(2, h, w));
        self.conv_into("row 14", "refine.conv14", x, y, [0, 3, 3], ConvSpec::d2(3, 1, 1, false), false, None)?;
        let dref = self.tensor("disp_refined", Shape::map(1, h, w));
        let occ = self.tensor("occlusion", Shape::map(1, h, w));
        let res = Slice { t: y.t, c0: 0, c: 1 };
        let logit = Slice { t: y.t, c0: 1, c: 1 };
        self.node("rows 15-16 dref = max(0, DL + R), O = sigmoid".into(), Elementwise::RefineOutput, vec![dl, res, logit], vec![dref, occ]);
        Ok((dref, occ))
    }
}

/// Builds the graph of `config` for a padded `height x width` input.
pub fn build(config: &Config, height: u32, width: u32, opts: GraphOptions) -> Result<Graph> {
    let cfg = config.clone();
    if height == 0 || width == 0 || !height.is_multiple_of(cfg.pad_multiple) || !width.is_multiple_of(cfg.pad_multiple) {
        return Err(Error::InvalidArgument(format!(
            "graph size {width}x{height} is not a positive multiple of {}", cfg.pad_multiple)));
    }
    let g = Graph { tensors: Vec::new(), nodes: Vec::new(), left: 0, right: 1, outputs: BTreeMap::new(), layers: Vec::new(), height, width };
    let mut b = Builder { g, config: cfg.clone(), regression: opts.regression, stage: "input" };
    let il = b.tensor("left image", Shape::map(3, height, width));
    let ir = b.tensor("right image", Shape::map(3, height, width));
    // rows 2-35, shared weights
    let fl = b.features(il, "left")?;
    let fr = b.features(ir, "right")?;
    // row 36: cost volume by subtraction, both views, D/4 planes; row 37, the first 3x3x3
    // conv over it, is computed from 2D convolutions of fL and fR, so the volume itself is
    // only built when asked for (its output)
    b.stage = "cost volume";
    let planes = cfg.maxdisp / 4;
    let sf = b.shape(fl);
    let cost = opts.intermediates.then(|| {
        let cost = b.tensor("row 36 cost volume", Shape::new(2 * sf.c, planes, sf.h, sf.w));
        b.node("row 36 cost volume".into(), CostVolume { planes }, vec![fl, fr], vec![cost]);
        cost
    });
    b.stage = "cost volume and row 37";
    let layer = "filter.conv37";
    b.layer(layer, Layer::Conv { cout: 32, cin: 2 * sf.c, k: [3, 3, 3], bn: true })?;
    let x37 = b.tensor(layer, Shape::new(32, planes, sf.h, sf.w));
    b.node(format!("rows 36-37 cost volume + {layer}"), CostConv { layer: layer.into(), planes }, vec![fl, fr], vec![x37]);
    b.stage = "cost filtering row 38";
    let x38 = b.conv3d("row 38", "filter.conv38", x37, 1, 1, None)?;
    // rows 39-62: three dilated residual blocks with their heads
    // (row 61's deconv adds row 38 itself: its output feeds head 3 only)
    let (y45, x40) = b.filter_block(1, x38, None, None)?;
    let (y53, x48) = b.filter_block(2, y45, Some(x40), None)?;
    let (in62, _) = b.filter_block(3, y53, Some(x48), Some(x38))?;
    let mut outputs = BTreeMap::new();
    b.stage = "heads";
    let c3 = b.head(3, in62)?;
    let mut costs = vec![(3u32, c3)];
    if opts.all_heads {
        b.stage = "heads";
        let in46 = b.add_row38(1, y45, x38);
        let c1 = b.head(1, in46)?;
        let in54 = b.add_row38(2, y53, x38);
        let c2 = b.head(2, in54)?;
        costs.insert(0, (1, c1));
        costs.insert(1, (2, c2));
    }
    let mut d3 = None;
    for (k, c) in &costs {
        let (d, conf) = b.regression(*k, *c, *k == 3 && opts.confidence);
        outputs.insert(GraphOutput::disp(*k), d.t);
        if let Some(conf) = conf {
            outputs.insert(GraphOutput::Confidence, conf.t);
        }
        if *k == 3 {
            d3 = Some(d);
        }
    }
    if cfg.refinement {
        let (dref, occ) = b.refinement(il, ir, d3.unwrap())?;
        outputs.insert(GraphOutput::DispRefined, dref.t);
        outputs.insert(GraphOutput::Occlusion, occ.t);
    }
    if opts.intermediates {
        outputs.insert(GraphOutput::FeaturesLeft, fl.t);
        outputs.insert(GraphOutput::FeaturesRight, fr.t);
        outputs.insert(GraphOutput::CostVolume, cost.expect("built with intermediates").t);
        for (k, c) in &costs {
            outputs.insert(GraphOutput::cost(*k), c.t);
        }
    }
    b.g.outputs = outputs;
    Ok(b.g)
}

/// Every layer the architecture of `config` reads (all heads: the weight file holds them).
pub fn layers(config: &Config) -> Result<Vec<(String, Layer)>> {
    let m = config.pad_multiple;
    Ok(build(config, m, m, GraphOptions { all_heads: true, ..Default::default() })?.layers)
}
