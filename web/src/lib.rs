//! latentact on a web page: the bindings `web/www` calls.
//!
//! `Engine.start()` opens a context on the page's WebGPU. Then:
//! - `checkKernel` runs one op of `kernel run` on inputs the native build
//!   wrote and compares its outputs with the native outputs (the self-check);
//! - `loadLatentAct` + `predict` run LatentAct on a few clips, skin the
//!   predicted hands with MANO on the GPU, and compare with the native
//!   prediction.
//!
//! Nothing here blocks: every readback is awaited (a page cannot wait for
//! its GPU), so the methods that read back return promises. The engine's
//! state sits behind `Rc<RefCell<..>>` because a promise must own what it
//! uses after the page's call has returned.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::path::Path;
use std::rc::Rc;
use std::sync::Arc;

use js_sys::{Float32Array, Object, Promise, Reflect, Uint32Array};
use latentact::data::ClipBatch;
use latentact::model::interpred::LatentActPredictor;
use latentact::model::registry::{latentact_from_bytes, LatentActBytes};
use latentact::model::trajectory::skin_with_procedural_hand;
use latentact::model::{Conditioning, Prediction, Preset, Setting, Variant};
use latentact::ops::registry::{Attrs, Inputs};
use latentact::runtime::{Context, ContextOptions, DType, Tensor};
use latentact::tensor_io::{parse_safetensors, HostTensor};
use wasm_bindgen::prelude::*;
use wasm_bindgen_futures::future_to_promise;

/// What the page holds: the context, the loaded model and the last prediction.
struct State {
    ctx: Arc<Context>,
    latentact: Option<LatentActPredictor>,
    /// The last prediction and its skinned vertices.
    last: Option<(Prediction, Vec<f32>)>,
}

/// The engine a page drives (`await Engine.start()`).
#[wasm_bindgen]
pub struct Engine {
    state: Rc<RefCell<State>>,
}

fn js_err(e: impl std::fmt::Display) -> JsValue {
    JsError::new(&format!("{e:#}")).into()
}

#[wasm_bindgen]
impl Engine {
    /// Opens a context on the browser's WebGPU adapter.
    pub async fn start() -> Result<Engine, JsValue> {
        let ctx = Context::with_options_async(ContextOptions::default())
            .await
            .map_err(js_err)?;
        Ok(Engine {
            state: Rc::new(RefCell::new(State {
                ctx,
                latentact: None,
                last: None,
            })),
        })
    }

    /// The adapter's name and driver, as the native CLI prints them.
    pub fn adapter(&self) -> String {
        self.state.borrow().ctx.adapter_name()
    }

    /// Runs op `op` with attributes `attrs` ("k=v" lines) on the tensors of
    /// the safetensors bytes `inputs`, and compares every output with the
    /// tensor of that name in `expected`: |got − want| ≤ atol + rtol·|want|.
    /// Resolves to a JSON report `{op, outputs: [{name, shape, max_abs_err,
    /// worst_index, got, want, bad, first_bad, ok}], ok}` (got and want at the
    /// worst index; bad counts the elements out of tolerance).
    #[wasm_bindgen(js_name = checkKernel)]
    pub fn check_kernel(
        &self,
        op: String,
        attrs: String,
        inputs: Vec<u8>,
        expected: Vec<u8>,
        atol: f32,
        rtol: f32,
    ) -> Promise {
        let ctx = self.state.borrow().ctx.clone();
        future_to_promise(async move {
            check_kernel(&ctx, &op, &attrs, &inputs, &expected, atol, rtol)
                .await
                .map(|report| JsValue::from_str(&report))
                .map_err(js_err)
        })
    }

    /// Loads LatentAct's three checkpoints (preset `preset`, clips of
    /// `frames` frames with the feature widths of `clips`, a clip batch file).
    #[wasm_bindgen(js_name = loadLatentAct)]
    pub fn load_latentact(
        &self,
        preset: String,
        clips: Vec<u8>,
        intercode: Vec<u8>,
        indexer: Vec<u8>,
        interpred: Vec<u8>,
    ) -> Result<(), JsValue> {
        let batch = ClipBatch::from_safetensors(&clips, "clips").map_err(js_err)?;
        let mut preset = Preset::by_name(&preset).map_err(js_err)?;
        preset.frames = batch.frames;
        let mut state = self.state.borrow_mut();
        let model = latentact_from_bytes(
            &state.ctx,
            &preset,
            batch.dims,
            LatentActBytes {
                intercode: (&intercode, Path::new("intercode.safetensors")),
                indexer: (&indexer, Path::new("indexer.safetensors")),
                interpred: (&interpred, Path::new("interpred.safetensors")),
            },
        )
        .map_err(js_err)?;
        state.latentact = Some(model);
        Ok(())
    }

    /// Predicts the clips of the batch file `clips` in `setting` (forecast |
    /// interp) with the hand visible, and skins the predicted hands. Resolves
    /// to `{clips, frames, trajectory, contactLogits, vertices, faces}`
    /// (Float32Arrays [B·T·70], [B·T·778], [B·T·778·3]; Uint32Array [1538·3]).
    pub fn predict(&self, clips: Vec<u8>, setting: String) -> Promise {
        let state = self.state.clone();
        future_to_promise(async move { predict(&state, &clips, &setting).await.map_err(js_err) })
    }

    /// Compares the last prediction with the native one (safetensors with
    /// `trajectory`, `contact_logits` and `vertices`): JSON
    /// `{max_abs_trajectory, max_abs_logits, max_abs_vertices}`.
    #[wasm_bindgen(js_name = compareWithNative)]
    pub fn compare_with_native(&self, native: Vec<u8>) -> Result<String, JsValue> {
        let state = self.state.borrow();
        let (last, vertices) = state
            .last
            .as_ref()
            .ok_or_else(|| js_err("nothing predicted yet"))?;
        let tensors = parse_safetensors(&native, Path::new("native prediction")).map_err(js_err)?;
        let mut diffs = BTreeMap::new();
        for (name, got) in [
            ("trajectory", &last.trajectory),
            ("contact_logits", &last.contact_logits),
            ("vertices", vertices),
        ] {
            let want = f32_tensor(&tensors, name, "native prediction").map_err(js_err)?;
            if want.len() != got.len() {
                return Err(js_err(format!(
                    "native {name} has {} values, the page predicted {}",
                    want.len(),
                    got.len()
                )));
            }
            diffs.insert(name, max_abs_diff(got, &want).0);
        }
        Ok(format!(
            "{{\"max_abs_trajectory\":{},\"max_abs_logits\":{},\"max_abs_vertices\":{}}}",
            json_f32(diffs["trajectory"]),
            json_f32(diffs["contact_logits"]),
            json_f32(diffs["vertices"])
        ))
    }
}

async fn check_kernel(
    ctx: &Arc<Context>,
    op_name: &str,
    attrs: &str,
    inputs: &[u8],
    expected: &[u8],
    atol: f32,
    rtol: f32,
) -> anyhow::Result<String> {
    let pairs: Vec<String> = attrs
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(String::from)
        .collect();
    let attrs = Attrs::parse(&pairs).map_err(|e| anyhow::anyhow!(e))?;
    let mut tensors = BTreeMap::new();
    for (name, t) in parse_safetensors(inputs, Path::new("inputs"))? {
        tensors.insert(name, t.to_device(ctx)?);
    }
    let inputs = Inputs {
        ctx: ctx.clone(),
        tensors,
    };
    // The registry's ops, and skinning with the bundled hand (no readback).
    let op = latentact::mano::find_op(op_name)
        .ok_or_else(|| anyhow::anyhow!("unknown op {op_name:?}"))?;
    let outputs = (op.run)(&inputs, &attrs)?;
    let want = parse_safetensors(expected, Path::new("expected"))?;
    let mut rows = Vec::new();
    let mut all_ok = true;
    for (name, t) in outputs {
        let got = read_f32(&t).await?;
        let exp = f32_tensor(&want, &name, "expected")?;
        anyhow::ensure!(
            exp.len() == got.len(),
            "output {name:?}: {} values here, {} natively",
            got.len(),
            exp.len()
        );
        let (max_err, worst) = max_abs_diff(&got, &exp);
        let bad: Vec<usize> = got
            .iter()
            .zip(exp.iter())
            .enumerate()
            .filter(|(_, (g, w))| !within(**g, **w, atol, rtol))
            .map(|(i, _)| i)
            .collect();
        let ok = bad.is_empty();
        all_ok &= ok;
        rows.push(format!(
            "{{\"name\":\"{name}\",\"shape\":{:?},\"max_abs_err\":{},\"worst_index\":{worst},\
             \"got\":{},\"want\":{},\"bad\":{},\"first_bad\":{},\"ok\":{ok}}}",
            t.shape(),
            json_f32(max_err),
            json_f32(got.get(worst).copied().unwrap_or(0.0)),
            json_f32(exp.get(worst).copied().unwrap_or(0.0)),
            bad.len(),
            bad.first().map_or(-1, |&i| i as i64),
        ));
    }
    Ok(format!(
        "{{\"op\":\"{op_name}\",\"outputs\":[{}],\"ok\":{all_ok}}}",
        rows.join(",")
    ))
}

async fn predict(
    state: &Rc<RefCell<State>>,
    clips: &[u8],
    setting: &str,
) -> anyhow::Result<JsValue> {
    let batch = ClipBatch::from_safetensors(clips, "clips")?;
    let setting = match setting {
        "forecast" => Setting::Forecast,
        "interp" => Setting::Interp,
        other => anyhow::bail!("setting {other:?}: expected forecast or interp"),
    };
    let cond = Conditioning {
        setting,
        variant: Variant::Hand,
        stochastic: false,
    };
    // Record under the borrow; await with it released.
    let (ctx, on_device) = {
        let mut s = state.borrow_mut();
        let ctx = s.ctx.clone();
        let model = s
            .latentact
            .as_mut()
            .ok_or_else(|| anyhow::anyhow!("load LatentAct first (loadLatentAct)"))?;
        (ctx, model.predict_on_device(&batch, cond)?)
    };
    let pred = on_device.read_async().await?;
    let skinned = skin_with_procedural_hand(&ctx, &pred.trajectory)?;
    let vertices = skinned.vertices.to_vec_async().await?;
    let faces: Vec<u32> = latentact::mano::procedural::right_hand()
        .faces
        .iter()
        .flatten()
        .copied()
        .collect();

    let out = Object::new();
    let set = |k: &str, v: &JsValue| Reflect::set(&out, &JsValue::from_str(k), v).map(|_| ());
    let js = |e: JsValue| anyhow::anyhow!("building the result object: {e:?}");
    set("clips", &JsValue::from(batch.len() as u32)).map_err(js)?;
    set("frames", &JsValue::from(pred.frames as u32)).map_err(js)?;
    set(
        "trajectory",
        &Float32Array::from(&pred.trajectory[..]).into(),
    )
    .map_err(js)?;
    set(
        "contactLogits",
        &Float32Array::from(&pred.contact_logits[..]).into(),
    )
    .map_err(js)?;
    set("vertices", &Float32Array::from(&vertices[..]).into()).map_err(js)?;
    set("faces", &Uint32Array::from(&faces[..]).into()).map_err(js)?;
    state.borrow_mut().last = Some((pred, vertices));
    Ok(out.into())
}

/// A device tensor's values as f32 (u32 outputs, such as indices, converted).
async fn read_f32(t: &Tensor) -> anyhow::Result<Vec<f32>> {
    Ok(match t.dtype() {
        DType::F32 => t.to_vec_async().await?,
        DType::U32 => t
            .to_vec_u32_async()
            .await?
            .into_iter()
            .map(|v| v as f32)
            .collect(),
    })
}

fn f32_tensor<'a>(
    tensors: &'a BTreeMap<String, HostTensor>,
    name: &str,
    what: &str,
) -> anyhow::Result<std::borrow::Cow<'a, [f32]>> {
    match tensors.get(name) {
        Some(HostTensor::F32 { data, .. }) => Ok(data.as_slice().into()),
        Some(HostTensor::U32 { data, .. }) => Ok(data.iter().map(|&v| v as f32).collect()),
        None => anyhow::bail!("{what} has no tensor {name:?}"),
    }
}

/// |got − want| ≤ atol + rtol·|want|; false when either is NaN.
fn within(got: f32, want: f32, atol: f32, rtol: f32) -> bool {
    (got - want).abs() <= atol + rtol * want.abs()
}

/// The largest |a − b| and where it is (NaN on either side counts as infinite).
fn max_abs_diff(a: &[f32], b: &[f32]) -> (f32, usize) {
    let mut worst = (0.0f32, 0usize);
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        let d = if x.is_nan() || y.is_nan() {
            f32::INFINITY
        } else {
            (x - y).abs()
        };
        if d > worst.0 {
            worst = (d, i);
        }
    }
    worst
}

/// JSON has no infinity: write it as a large number the page can still compare.
fn json_f32(v: f32) -> String {
    if v.is_finite() {
        format!("{v:e}")
    } else {
        "1e38".into()
    }
}
