//! Weight-file loading: every kind of bad file gives its own clear error, never a panic.

use std::collections::HashMap;
use std::path::Path;

use drnet_wgpu::model::{Network, WeightFile};
use safetensors::tensor::TensorView;
use safetensors::Dtype;

fn original() -> Vec<u8> {
    std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tiny_refine.weights.safetensors")).unwrap()
}

/// Rewrites the golden weight file through `edit(tensors, metadata)`.
fn rewrite(edit: impl FnOnce(&mut Vec<(String, Dtype, Vec<usize>, Vec<u8>)>, &mut HashMap<String, String>)) -> Vec<u8> {
    let bytes = original();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let mut metadata = meta.metadata().clone().unwrap();
    let mut tensors: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> =
        st.tensors().into_iter().map(|(n, v)| (n, v.dtype(), v.shape().to_vec(), v.data().to_vec())).collect();
    edit(&mut tensors, &mut metadata);
    let views: Vec<(String, TensorView)> =
        tensors.iter().map(|(n, d, s, b)| (n.clone(), TensorView::new(*d, s.clone(), b).unwrap())).collect();
    safetensors::serialize(views, &Some(metadata)).unwrap()
}

fn load_error(bytes: &[u8]) -> String {
    match WeightFile::from_bytes(bytes).and_then(|f| Network::load(&f)) {
        Ok(_) => panic!("a bad weight file loaded"),
        Err(e) => e.to_string(),
    }
}

fn expect(bytes: &[u8], needle: &str) {
    let e = load_error(bytes);
    assert!(e.contains(needle), "error '{e}' does not mention '{needle}'");
}

#[test]
fn the_golden_file_loads() {
    let f = WeightFile::from_bytes(&original()).unwrap();
    let net = Network::load(&f).unwrap();
    assert!(net.config.refinement);
    assert!(net.convs.contains_key("refine.conv14") && net.deconvs.contains_key("filter.block3.deconv61"));
}

#[test]
fn missing_tensor() {
    let b = rewrite(|t, _| t.retain(|(n, ..)| n != "refine.conv14.bias"));
    expect(&b, "missing tensor 'refine.conv14.bias'");
}

#[test]
fn wrong_shape() {
    let b = rewrite(|t, _| {
        let e = t.iter_mut().find(|(n, ..)| n == "pool.conv35.bias").unwrap();
        e.2 = vec![16];
        e.3.truncate(16 * 2);
    });
    expect(&b, "'pool.conv35.bias' has shape [16], expected [32]");
}

#[test]
fn unsupported_dtype() {
    let b = rewrite(|t, _| {
        let e = t.iter_mut().find(|(n, ..)| n == "pool.conv35.bias").unwrap();
        e.1 = Dtype::I16;
    });
    expect(&b, "'pool.conv35.bias' has dtype I16");
}

#[test]
fn non_finite_weight() {
    let b = rewrite(|t, _| {
        let e = t.iter_mut().find(|(n, ..)| n == "feature.conv2.conv.weight").unwrap();
        assert_eq!(e.1, Dtype::F16);
        e.3[10..12].copy_from_slice(&half::f16::NAN.to_le_bytes());
    });
    expect(&b, "'feature.conv2.conv.weight' holds a non-finite value");
}

#[test]
fn unexpected_tensor() {
    let b = rewrite(|t, _| t.push(("extra.weight".into(), Dtype::F32, vec![2], vec![0; 8])));
    expect(&b, "unexpected tensor(s) for this config, e.g. 'extra.weight'");
}

#[test]
fn bad_metadata() {
    expect(&rewrite(|_, m| { m.insert("format_version".into(), "2".into()); }), "unsupported format_version");
    expect(&rewrite(|_, m| { m.remove("config"); }), "no 'config' metadata");
    expect(&rewrite(|_, m| { m.insert("config".into(), "{\"maxdisp\": 12".into()); }), "config metadata");
    expect(&rewrite(|_, m| { m.insert("format".into(), "other".into()); }), "metadata format is 'other'");
    let cfg = |m: &mut HashMap<String, String>| m.get_mut("config").unwrap().replace("\"maxdisp\": 32", "\"maxdisp\": 36");
    expect(&rewrite(|_, m| { let c = cfg(m); m.insert("config".into(), c); }), "maxdisp must be a positive multiple of 8");
    let unknown = |m: &mut HashMap<String, String>| m.get_mut("config").unwrap().replacen('{', "{\"colour\": 1, ", 1);
    expect(&rewrite(|_, m| { let c = unknown(m); m.insert("config".into(), c); }), "unknown field `colour`");
}

#[test]
fn truncated_file() {
    let b = original();
    for cut in [b.len() - 1000, 100, 7] {
        expect(&b[..cut], "not a readable safetensors file");
    }
}

#[test]
fn header_that_lies_about_sizes() {
    let mut b = original();
    let n = u64::from_le_bytes(b[..8].try_into().unwrap()) as usize;
    let header = String::from_utf8(b[8..8 + n].to_vec()).unwrap();
    // claim 99 channels for a 32-value tensor: the byte range no longer fits the shape
    let entry = header.find("\"feature.conv2.bn.bias\"").unwrap();
    let shape = entry + header[entry..].find("\"shape\":[32]").unwrap() + "\"shape\":[".len();
    b[8 + shape..8 + shape + 2].copy_from_slice(b"99");
    expect(&b, "not a readable safetensors file");
    // and a header length past the end of the file
    let mut c = original();
    let past = (c.len() as u64 * 2).to_le_bytes();
    c[..8].copy_from_slice(&past);
    expect(&c, "not a readable safetensors file");
}
