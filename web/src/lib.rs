//! StereoDRNet in a web page: the engine built for `wasm32-unknown-unknown` on the browser's
//! WebGPU, with the few entry points the page (`web/main.js`) calls. The kernels, weights
//! file, graph and checks are the native engine's; only the waits differ (every readback is
//! awaited through the browser's event loop: `Engine::infer_async`, `Gpu::self_check_async`).
//!
//! Built by `scripts/build-web.sh`; on targets other than wasm32 this crate is empty.
#![cfg(target_arch = "wasm32")]

use std::cell::RefCell;
use std::rc::Rc;
use std::sync::Arc;

use drnet_wgpu::io::{colorize_disparity, decode_rgb, FloatMap};
use drnet_wgpu::{Engine, Gpu, GpuOptions, InferOptions};
use js_sys::{Float32Array, Object, Reflect, Uint8ClampedArray};
use wasm_bindgen::prelude::*;
use web_time::Instant;

thread_local! {
    /// The engine [`open`] made (the page has one).
    static ENGINE: RefCell<Option<Rc<Engine>>> = const { RefCell::new(None) };
}

fn error(e: drnet_wgpu::Error) -> JsError {
    JsError::new(&e.to_string())
}

fn set(o: &Object, key: &str, value: impl Into<JsValue>) {
    // (setting a property of a plain object cannot fail)
    let _ = Reflect::set(o, &JsValue::from_str(key), &value.into());
}

/// Opens the browser's WebGPU adapter with every limit it offers (the engine refuses one below
/// what its kernels need, saying which limit), runs the self-check of every kernel against the
/// CPU's answers, and loads the weights (the bytes of a `.safetensors` file). Returns
/// `{adapter, backend, driver, limits: {...}, selfCheck, selfCheckSeconds, loadSeconds}`.
/// `max_texture_dimension_3d` asks for less than the adapter offers (to see the refusal of a
/// device below the engine's needs).
#[wasm_bindgen]
pub async fn open(weights: Vec<u8>, max_texture_dimension_3d: Option<u32>) -> Result<JsValue, JsError> {
    console_panics();
    let opts = GpuOptions { max_texture_dimension_3d, ..Default::default() };
    let gpu = Arc::new(Gpu::new_async(&opts).await.map_err(error)?);
    let report = gpu.self_check_async().await.map_err(error)?;
    let t0 = Instant::now();
    let engine = Engine::from_bytes(gpu.clone(), &weights).map_err(error)?.with_auto_scale(false);
    let load = t0.elapsed().as_secs_f64();
    let o = Object::new();
    set(&o, "adapter", gpu.info.name.as_str());
    set(&o, "backend", format!("{:?}", gpu.info.backend));
    set(&o, "driver", format!("{} {}", gpu.info.driver, gpu.info.driver_info).trim());
    set(&o, "deviceType", format!("{:?}", gpu.info.device_type));
    set(&o, "subgroups", format!("{}..{} lanes (the kernels take their plain paths in a browser)", gpu.info.subgroup_min_size, gpu.info.subgroup_max_size));
    let l = &gpu.limits;
    let limits = Object::new();
    for (k, v) in [
        ("maxTextureDimension3D", l.max_texture_dimension_3d as f64),
        ("maxBufferSize", l.max_buffer_size as f64),
        ("maxStorageBufferBindingSize", l.max_storage_buffer_binding_size as f64),
        ("maxUniformBufferBindingSize", l.max_uniform_buffer_binding_size as f64),
        ("maxStorageTexturesPerShaderStage", l.max_storage_textures_per_shader_stage as f64),
        ("maxComputeWorkgroupStorageSize", l.max_compute_workgroup_storage_size as f64),
        ("maxComputeInvocationsPerWorkgroup", l.max_compute_invocations_per_workgroup as f64),
    ] {
        set(&limits, k, v);
    }
    set(&o, "limits", limits);
    set(&o, "selfCheck", report.to_string());
    set(&o, "selfCheckSeconds", report.elapsed.as_secs_f64());
    set(&o, "loadSeconds", load);
    set(&o, "maxdisp", engine.config().maxdisp);
    ENGINE.with(|e| *e.borrow_mut() = Some(Rc::new(engine)));
    Ok(o.into())
}

/// Runs the network on a stereo pair (the bytes of two PNG or JPEG files, decoded here as the
/// command line decodes them) at scale 1. Returns `{width, height, disparity, occlusion}`
/// (Float32Array, row-major, px and probability), the disparity colour-mapped as the command
/// line's `_color.png` (`disparityRgba`, with its `range`), the occlusion as grey
/// (`occlusionRgba`), the left image (`leftRgba`, the point cloud's colours) and the times in
/// seconds (`decodeSeconds`, `networkSeconds`: upload, network and readback).
#[wasm_bindgen]
pub async fn infer(left: Vec<u8>, right: Vec<u8>) -> Result<JsValue, JsError> {
    let engine = ENGINE.with(|e| e.borrow().clone()).ok_or_else(|| JsError::new("the engine is not open yet (call open first)"))?;
    let t0 = Instant::now();
    let l = decode_rgb("left image", &left).map_err(error)?;
    let r = decode_rgb("right image", &right).map_err(error)?;
    let decode = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let out = engine.infer_async(&l, &r, &InferOptions::default()).await.map_err(error)?;
    let network = t1.elapsed().as_secs_f64();
    let (w, h) = (out.width as usize, out.height as usize);
    let o = Object::new();
    set(&o, "width", out.width);
    set(&o, "height", out.height);
    set(&o, "decodeSeconds", decode);
    set(&o, "networkSeconds", network);
    let map = FloatMap::new(w, h, out.disparity.clone()).map_err(error)?;
    let (rgb, (lo, hi)) = colorize_disparity(&map, None);
    set(&o, "disparityRgba", rgba(&rgb, |p| [p[0], p[1], p[2]], 3));
    let range = js_sys::Array::of2(&JsValue::from_f64(lo as f64), &JsValue::from_f64(hi as f64));
    set(&o, "range", range);
    set(&o, "disparity", Float32Array::from(&out.disparity[..]));
    if let Some(occ) = &out.occlusion {
        set(&o, "occlusion", Float32Array::from(&occ[..]));
        let grey: Vec<u8> = occ.iter().map(|&p| if p.is_finite() { (p.clamp(0.0, 1.0) * 255.0).round() as u8 } else { 0 }).collect();
        set(&o, "occlusionRgba", rgba(&grey, |p| [p[0], p[0], p[0]], 1));
    }
    let left8: Vec<u8> = l.data.iter().map(|&v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect();
    set(&o, "leftRgba", rgba(&left8, |p| [p[0], p[1], p[2]], 3));
    Ok(o.into())
}

/// RGBA8 pixels (opaque) from pixels of `ch` bytes through `f`.
fn rgba(px: &[u8], f: impl Fn(&[u8]) -> [u8; 3], ch: usize) -> Uint8ClampedArray {
    let mut v = Vec::with_capacity(px.len() / ch * 4);
    for p in px.chunks_exact(ch) {
        let [r, g, b] = f(p);
        v.extend_from_slice(&[r, g, b, 255]);
    }
    Uint8ClampedArray::from(&v[..])
}

/// A Rust panic shows in the browser's console with its message (and the page's error
/// line), not as an opaque `unreachable` trap alone.
fn console_panics() {
    use std::sync::Once;
    static HOOK: Once = Once::new();
    HOOK.call_once(|| {
        std::panic::set_hook(Box::new(|info| {
            let msg = format!("drnet-web panicked: {info}");
            web_sys_log(&msg);
            // the page's error handler shows it (a panic inside a future leaves its promise
            // pending: the trap that follows is all the page would see)
            if let Ok(drnet) = js_sys::Reflect::get(&js_sys::global(), &JsValue::from_str("drnet")) {
                let _ = js_sys::Reflect::set(&drnet, &JsValue::from_str("panic"), &JsValue::from_str(&msg));
            }
        }));
    });
}

#[wasm_bindgen]
extern "C" {
    #[wasm_bindgen(js_namespace = console, js_name = error)]
    fn web_sys_log(s: &str);
}
