//! Host-side preparation of the conditioning inputs of a batch: which image
//! variant (hand / hand removed) and which setting (forecast / interp) each
//! sample uses, the rows picked accordingly, and the first contact point.
//!
//! OUR CHOICE (the paper trains one model per evaluation setting): one model
//! per method serves all four settings. During training every sample draws
//! two fair coins: hand or hand-removed features (`image_features` vs
//! `image_features_nohand`, and the goal likewise), and forecast or interp
//! (the goal features vs a learned "unknown goal" vector). At prediction the
//! `Conditioning` picks both for the whole batch. The coins come from a host
//! generator seeded from the training `Mode`'s device-RNG state, which is
//! then advanced, so a run is reproducible and resumable from that state.

use crate::autograd::{elementwise as ag, shape::concat, Tape, Var};
use crate::choice::Choice;
use crate::data::ClipBatch;
use crate::nn::{Bound, HostRng, Mode, ParamStore};
use crate::runtime::{Result, Tensor};

use super::contact_module::{ContactModule, ContactRows, ContactVolume};

use super::{Conditioning, Setting, Variant};

/// A host generator for one training step's coin flips (settings, quantize
/// dropout), seeded from `mode`'s RNG state, which it advances so the next
/// step draws differently.
pub fn step_rng(mode: &mut Mode) -> HostRng {
    let s = mode.rng.state;
    let rng = HostRng::new((s.seed as u64).rotate_left(32) ^ s.offset ^ 0xC0FF_EE00_D15E_A5E5);
    mode.rng.take(1);
    rng
}

/// Which conditioning a model trains on: every setting (ours, the coins
/// above) or one (the official code: an Indexer, an InterPred and a
/// baseline per setting, `--only_first` for forecasting, `--interpolate`,
/// `--use_inpaint` for the hand removed).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TrainedFor {
    /// OUR CHOICE: each sample draws its setting and variant.
    #[default]
    All,
    /// Every sample takes this setting and variant, in training and in the
    /// validation loss.
    One(Setting, Variant),
}

impl Choice for TrainedFor {
    const ALL: &'static [TrainedFor] = &[
        TrainedFor::All,
        TrainedFor::One(Setting::Forecast, Variant::Hand),
        TrainedFor::One(Setting::Forecast, Variant::NoHand),
        TrainedFor::One(Setting::Interp, Variant::Hand),
        TrainedFor::One(Setting::Interp, Variant::NoHand),
    ];
    const WHAT: &'static str = "a training setting";

    /// `all`, or `<setting>-<variant>` (`forecast-hand`, `interp-nohand` ...).
    fn name(self) -> &'static str {
        match self {
            TrainedFor::All => "all",
            TrainedFor::One(Setting::Forecast, Variant::Hand) => "forecast-hand",
            TrainedFor::One(Setting::Forecast, Variant::NoHand) => "forecast-nohand",
            TrainedFor::One(Setting::Interp, Variant::Hand) => "interp-hand",
            TrainedFor::One(Setting::Interp, Variant::NoHand) => "interp-nohand",
        }
    }
}

crate::serde_by_name!(TrainedFor);

impl TrainedFor {
    fn fixed(self) -> Option<Conditioning> {
        match self {
            TrainedFor::All => None,
            TrainedFor::One(setting, variant) => Some(Conditioning {
                setting,
                variant,
                stochastic: false,
            }),
        }
    }
}

/// Which image features InterCode's decoder reads while InterCode trains.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum InterCodeImages {
    /// OUR CHOICE: the first frame's features (hand or hand removed by the
    /// sample's coin), repeated over T: what every later stage sees.
    #[default]
    First,
    /// The official decoder (`train.py` without `--only_first`,
    /// `t2m_dataset.py` `feats[idx:idx+T]`): each frame's own hand-visible
    /// features. Needs a dataset with `frame_features` (`data synth
    /// --frame-features`). Only InterCode's own training, validation and
    /// reconstruction read them; every later stage has the test-time inputs.
    PerFrame,
}

impl Choice for InterCodeImages {
    const ALL: &'static [InterCodeImages] = &[InterCodeImages::First, InterCodeImages::PerFrame];
    const WHAT: &'static str = "an InterCode image input";

    fn name(self) -> &'static str {
        match self {
            InterCodeImages::First => "first",
            InterCodeImages::PerFrame => "per-frame",
        }
    }
}

crate::serde_by_name!(InterCodeImages);

impl InterCodeImages {
    /// A phrase for reports.
    pub fn describe(self) -> &'static str {
        match self {
            InterCodeImages::First => "the first frame's features on every frame (ours)",
            InterCodeImages::PerFrame => "each frame's own features (official)",
        }
    }
}

/// How the stages after InterCode (the Indexer, InterPred, LatentAct-Diff)
/// take the goal image of the interpolation setting.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum GoalInput {
    /// OUR CHOICE: a goal slot of its own beside the first image, holding the
    /// goal features (interp) or the learned `goal_unknown` (forecast).
    #[default]
    Slot,
    /// The official data loader (`--interpolate`): the first and the goal
    /// frame's features summed into the one image input, the first alone
    /// when forecasting. The goal slot then holds zeros, so its weights
    /// take no part (the official models have no such slot); HCTFormer
    /// always sums.
    Sum,
}

impl Choice for GoalInput {
    const ALL: &'static [GoalInput] = &[GoalInput::Slot, GoalInput::Sum];
    const WHAT: &'static str = "a goal input";

    fn name(self) -> &'static str {
        match self {
            GoalInput::Slot => "slot",
            GoalInput::Sum => "sum",
        }
    }
}

crate::serde_by_name!(GoalInput);

impl GoalInput {
    /// A phrase for reports.
    pub fn describe(self) -> &'static str {
        match self {
            GoalInput::Slot => "a goal slot beside the first image (ours)",
            GoalInput::Sum => "the first and goal features summed into one input (official)",
        }
    }
}

/// Per-sample choices of one batch.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Choices {
    /// Hand-visible features (else hand removed).
    pub hand: Vec<bool>,
    /// Interpolation: the goal features are given (else forecast: unknown goal).
    pub interp: Vec<bool>,
}

impl Choices {
    /// Fair coins per sample (from `step_rng`).
    pub fn draw(b: usize, rng: &mut HostRng) -> Choices {
        let mut hand = Vec::with_capacity(b);
        let mut interp = Vec::with_capacity(b);
        for _ in 0..b {
            hand.push(rng.uniform() < 0.5);
            interp.push(rng.uniform() < 0.5);
        }
        Choices { hand, interp }
    }

    /// A training step's choices: the coins (drawn in every case, so the
    /// generator's stream does not depend on `trained_for`), or the one
    /// setting a model is trained for.
    pub fn train(b: usize, rng: &mut HostRng, trained_for: TrainedFor) -> Choices {
        let coins = Choices::draw(b, rng);
        match trained_for.fixed() {
            None => coins,
            Some(c) => Choices::fixed(b, c),
        }
    }

    /// The validation loss's choices: `eval_default`, or the one setting a
    /// model is trained for.
    pub fn validation(b: usize, trained_for: TrainedFor) -> Choices {
        match trained_for.fixed() {
            None => Choices::eval_default(b),
            Some(c) => Choices::fixed(b, c),
        }
    }

    /// The same choice for every sample (prediction).
    pub fn fixed(b: usize, cond: Conditioning) -> Choices {
        Choices {
            hand: vec![cond.variant == Variant::Hand; b],
            interp: vec![cond.setting == Setting::Interp; b],
        }
    }

    /// Evaluation losses use one fixed, documented choice: hand-visible
    /// interpolation (all inputs given).
    pub fn eval_default(b: usize) -> Choices {
        Choices::fixed(
            b,
            Conditioning {
                setting: Setting::Interp,
                variant: Variant::Hand,
                stochastic: false,
            },
        )
    }

    /// [B, image] first-frame features, each row from the chosen variant.
    pub fn image_rows(&self, batch: &ClipBatch) -> Vec<f32> {
        pick_rows(
            &self.hand,
            &batch.image_features,
            &batch.image_features_nohand,
            batch.dims.image,
        )
    }

    /// [B, image] goal features of the chosen variant (used where `interp`).
    pub fn goal_rows(&self, batch: &ClipBatch) -> Vec<f32> {
        pick_rows(
            &self.hand,
            &batch.goal_features,
            &batch.goal_features_nohand,
            batch.dims.image,
        )
    }

    /// [B, 1]: 1.0 where the goal is given.
    pub fn interp_mask(&self) -> Vec<f32> {
        self.interp.iter().map(|&i| i as u8 as f32).collect()
    }
}

fn pick_rows(hand: &[bool], with: &[f32], without: &[f32], w: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(hand.len() * w);
    for (i, &h) in hand.iter().enumerate() {
        let src = if h { with } else { without };
        out.extend_from_slice(&src[i * w..(i + 1) * w]);
    }
    out
}

/// Whether each frame [B·T] has a contact point (`ClipBatch::contact_known`).
pub fn frame_has_contact(batch: &ClipBatch) -> Vec<bool> {
    batch.contact_known.clone()
}

/// The first frame with a contact point of each clip `[B]`, as an index
/// into the batch's B·T frames.
pub fn first_contact_frames(batch: &ClipBatch) -> Vec<Option<usize>> {
    let t = batch.frames;
    let has = frame_has_contact(batch);
    (0..batch.len())
        .map(|b| (b * t..(b + 1) * t).find(|&i| has[i]))
        .collect()
}

/// The first contact point of each clip (the first frame with contact):
/// points `[B·3]` (zeros where none) and whether there is one `[B]`.
pub fn first_contact_points(batch: &ClipBatch) -> (Vec<f32>, Vec<bool>) {
    let rows = point_rows(batch, &first_contact_frames(batch));
    (rows.points, rows.known)
}

/// The contact points of `frames` (indices into the batch's B·T frames;
/// None: a row without one).
fn point_rows(batch: &ClipBatch, frames: &[Option<usize>]) -> ContactRows {
    let mut points = vec![0.0; frames.len() * 3];
    for (row, f) in frames.iter().enumerate() {
        if let Some(i) = *f {
            points[row * 3..row * 3 + 3].copy_from_slice(&batch.contact_points[i * 3..i * 3 + 3]);
        }
    }
    ContactRows {
        points,
        known: frames.iter().map(Option::is_some).collect(),
        sites: None,
    }
}

/// What `contact` reads for the rows `frames` (indices into the batch's
/// B·T frames, None where a row has no contact): their contact points, and
/// for the official volume every contact vertex of each frame's true hand
/// (`ContactVolume::Vertices`).
pub fn contact_rows(
    ctx: &std::sync::Arc<crate::runtime::Context>,
    batch: &ClipBatch,
    frames: &[Option<usize>],
    contact: &ContactModule,
) -> Result<ContactRows> {
    let mut rows = point_rows(batch, frames);
    if contact.volume == ContactVolume::Vertices {
        rows.sites = Some(contact_vertex_sites(ctx, batch, frames)?);
    }
    Ok(rows)
}

/// Each row's contact vertices ([k·3], metres) on the bundled hand skinned
/// from the batch's raw trajectory; a frame with a point but no contact
/// labels (a user's clip) has that point alone.
fn contact_vertex_sites(
    ctx: &std::sync::Arc<crate::runtime::Context>,
    batch: &ClipBatch,
    frames: &[Option<usize>],
) -> Result<Vec<Vec<f32>>> {
    use super::trajectory::{BETAS, DIM, HAND_TRANS, POSE};
    let v = batch.dims.vertices;
    let labelled = |i: usize| batch.contacts[i * v..(i + 1) * v].iter().any(|&c| c > 0.5);
    let mut skin: Vec<usize> = frames
        .iter()
        .flatten()
        .copied()
        .filter(|&i| labelled(i))
        .collect();
    skin.sort_unstable();
    skin.dedup();
    // Row k of the skinned output is frame skin[k].
    let mut skinned = Vec::new();
    if !skin.is_empty() {
        let raw = batch.raw_trajectory();
        let cols = |r: std::ops::Range<usize>| -> Vec<f32> {
            skin.iter()
                .flat_map(|&i| raw[i * DIM + r.start..i * DIM + r.end].iter().copied())
                .collect()
        };
        let n = skin.len();
        let hand = super::losses::bundled_hand(ctx)?;
        let out = hand.model.forward(
            &Tensor::from_slice(ctx, &cols(POSE), &[n, POSE.len()])?,
            &Tensor::from_slice(ctx, &cols(BETAS), &[n, BETAS.len()])?,
            &Tensor::from_slice(ctx, &cols(HAND_TRANS), &[n, 3])?,
        )?;
        skinned = out.vertices.to_vec()?;
    }
    Ok(frames
        .iter()
        .map(|f| match *f {
            None => Vec::new(),
            Some(i) => match skin.binary_search(&i) {
                Ok(k) => {
                    let verts = &skinned[k * v * 3..(k + 1) * v * 3];
                    (0..v)
                        .filter(|&j| batch.contacts[i * v + j] > 0.5)
                        .flat_map(|j| verts[j * 3..j * 3 + 3].iter().copied())
                        .collect()
                }
                Err(_) => batch.contact_points[i * 3..i * 3 + 3].to_vec(),
            },
        })
        .collect())
}

/// Width of `joint_features`: image + text + the contact module's 32.
pub fn joint_width(dims: &crate::data::FeatureDims) -> usize {
    dims.image + dims.text + super::contact_module::FEATURES
}

/// [B, image + text + 32]: the official FeedForward's `combined_feats` of
/// one frame, which HCTFormer's `joint_mlp` reads and HCTDiff embeds as
/// its condition: the video feature (the first image, plus the goal image
/// in the interpolation setting, as the official loader sums them), the
/// text and the contact module's features of the first contact point.
pub fn joint_features(
    ctx: &std::sync::Arc<crate::runtime::Context>,
    store: &ParamStore,
    p: &Bound,
    tape: &Tape,
    batch: &ClipBatch,
    choices: &Choices,
    contact: &ContactModule,
) -> Result<Var> {
    let b = batch.len();
    let c = |v: &[f32], shape: &[usize]| -> Result<Var> {
        Ok(tape.constant(Tensor::from_slice(ctx, v, shape)?))
    };
    let image = c(&choices.image_rows(batch), &batch.image_shape())?;
    let goal = c(&choices.goal_rows(batch), &batch.image_shape())?;
    let video = ag::add(
        &image,
        &ag::mul(&goal, &c(&choices.interp_mask(), &[b, 1])?)?,
    )?;
    let text = c(&batch.text_features, &batch.text_shape())?;
    let rows = contact_rows(ctx, batch, &first_contact_frames(batch), contact)?;
    let contact = contact.forward(store, p, tape, &rows)?;
    concat(&[&video, &text, &contact], 1)
}

/// The per-clip conditioning inputs on the tape.
pub struct ClipInputs {
    /// [B, image]
    pub image: Var,
    /// [B, image]: goal features where interp, the learned unknown goal else.
    pub goal: Var,
    /// [B, text]
    pub text: Var,
    /// [B, 32]: contact features of the first contact point (unknown if none).
    pub contact: Var,
    /// [B, 3]: the first contact point (zeros if none).
    pub point: Var,
}

impl ClipInputs {
    /// `goal_unknown` names the learned `[image]` vector of the forecast
    /// setting; `goal_input` says where the goal goes.
    #[allow(clippy::too_many_arguments)]
    pub fn build(
        store: &ParamStore,
        p: &Bound,
        tape: &Tape,
        batch: &ClipBatch,
        choices: &Choices,
        contact: &ContactModule,
        goal_unknown: &str,
        goal_input: GoalInput,
    ) -> Result<ClipInputs> {
        let b = batch.len();
        let unknown = p.get(goal_unknown)?;
        let ctx = unknown.value.ctx().clone();
        let c = |v: &[f32], shape: &[usize]| -> Result<Var> {
            Ok(tape.constant(Tensor::from_slice(&ctx, v, shape)?))
        };
        let image = c(&choices.image_rows(batch), &batch.image_shape())?;
        let goal = c(&choices.goal_rows(batch), &batch.image_shape())?;
        let mask = choices.interp_mask();
        let given = ag::mul(&goal, &c(&mask, &[b, 1])?)?;
        let (image, goal) = match goal_input {
            GoalInput::Slot => {
                let inv: Vec<f32> = mask.iter().map(|m| 1.0 - m).collect();
                let goal = ag::add(&given, &ag::mul(&c(&inv, &[b, 1])?, unknown)?)?;
                (image, goal)
            }
            GoalInput::Sum => (
                ag::add(&image, &given)?,
                c(&vec![0.0; b * batch.dims.image], &batch.image_shape())?,
            ),
        };
        let text = c(&batch.text_features, &batch.text_shape())?;
        let rows = contact_rows(&ctx, batch, &first_contact_frames(batch), contact)?;
        let point = c(&rows.points, &[b, 3])?;
        let contact = contact.forward(store, p, tape, &rows)?;
        Ok(ClipInputs {
            image,
            goal,
            text,
            contact,
            point,
        })
    }

    /// [B, text + image + image + 32 + 3]: the Indexer's input.
    pub fn concat_all(&self) -> Result<Var> {
        concat(
            &[
                &self.text,
                &self.image,
                &self.goal,
                &self.contact,
                &self.point,
            ],
            1,
        )
    }
}

/// Width of `ClipInputs::concat_all`.
pub fn clip_input_width(dims: &crate::data::FeatureDims) -> usize {
    dims.text + 2 * dims.image + super::contact_module::FEATURES + 3
}

/// Every tensor of `store` frozen (a loaded dependency).
pub fn freeze_all(store: &mut ParamStore) {
    store.frozen = store.tensors.keys().cloned().collect();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_setting_fixes_every_sample_and_keeps_the_stream() {
        let one = TrainedFor::One(Setting::Forecast, Variant::NoHand);
        let (mut a, mut b) = (HostRng::new(9), HostRng::new(9));
        let fixed = Choices::train(16, &mut a, one);
        assert!(fixed.hand.iter().all(|&h| !h) && fixed.interp.iter().all(|&i| !i));
        let coins = Choices::train(16, &mut b, TrainedFor::All);
        assert!(coins.hand.iter().any(|&h| h) && coins.hand.iter().any(|&h| !h));
        // Both drew the coins, so what follows draws the same.
        assert_eq!(a.uniform(), b.uniform());
        assert_eq!(
            Choices::validation(4, TrainedFor::All),
            Choices::eval_default(4)
        );
        assert_eq!(
            Choices::validation(4, TrainedFor::One(Setting::Interp, Variant::Hand)),
            Choices::eval_default(4)
        );
        assert_eq!(Choices::validation(3, one), Choices::train(3, &mut a, one));
        for &t in TrainedFor::ALL {
            assert_eq!(TrainedFor::parse(t.name()), Ok(t));
        }
    }
}
