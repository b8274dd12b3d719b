//! Contact precision, recall and F1 (SPEC §6): a vertex is predicted in
//! contact when sigmoid(logit) > 0.5 (equivalently logit > 0) or, for
//! probabilities, p > 0.5; counts are micro-averaged, i.e. summed over every
//! frame × vertex entry of a split before the ratios are taken.
//!
//! Conventions for empty denominators (every 0/0 is 0, as scikit-learn's
//! `zero_division=0`): precision = 0 when nothing is predicted in contact,
//! recall = 0 when the ground truth has no contact, F1 = 0 when precision
//! and recall are both 0. So a split without any contact, predicted without
//! any contact, scores F1 = 0, not 1.

use std::ops::AddAssign;
use std::sync::Arc;

use serde::Serialize;

use crate::runtime::{grid_1d, shape_err, AdapterKind, Context, DType, Kernel, Result, Tensor};

use super::SOURCE;

crate::params! {
    /// Parameters of `contact_counts` (`kernels/metrics.wgsl`).
    pub(crate) struct ContactParams = ContactParams {
        n: u32,
        n_vec4: u32,
        // ceil(n / 16): steps of the packed loop.
        n_vec16: u32,
        threshold: f32,
    }
}

pub(super) const CONTACT_COUNTS: Kernel<ContactParams> = Kernel::new(SOURCE, "contact_counts");

const WG: u32 = 256;
/// Enough invocations to fill a large GPU (and its memory bus) several times.
const MAX_WORKGROUPS_GPU: u32 = 1024;
/// lavapipe runs a workgroup per core thread at a time; a few per core keep
/// them busy while bounding the workgroup-reduction overhead.
const MAX_WORKGROUPS_CPU: u32 = 16;

/// Confusion counts over contact entries (true negatives = entries − the rest).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct ContactCounts {
    pub true_positives: u64,
    pub false_positives: u64,
    pub false_negatives: u64,
    pub entries: u64,
}

impl ContactCounts {
    pub fn true_negatives(&self) -> u64 {
        self.entries - self.true_positives - self.false_positives - self.false_negatives
    }

    /// TP / (TP + FP); 0 when nothing is predicted in contact.
    pub fn precision(&self) -> f64 {
        ratio(
            self.true_positives,
            self.true_positives + self.false_positives,
        )
    }

    /// TP / (TP + FN); 0 when the ground truth has no contact.
    pub fn recall(&self) -> f64 {
        ratio(
            self.true_positives,
            self.true_positives + self.false_negatives,
        )
    }

    /// Harmonic mean of precision and recall; 0 when both are 0.
    pub fn f1(&self) -> f64 {
        let (p, r) = (self.precision(), self.recall());
        if p + r == 0.0 {
            0.0
        } else {
            2.0 * p * r / (p + r)
        }
    }
}

fn ratio(a: u64, b: u64) -> f64 {
    if b == 0 {
        0.0
    } else {
        a as f64 / b as f64
    }
}

impl AddAssign for ContactCounts {
    fn add_assign(&mut self, o: ContactCounts) {
        self.true_positives += o.true_positives;
        self.false_positives += o.false_positives;
        self.false_negatives += o.false_negatives;
        self.entries += o.entries;
    }
}

/// What the predicted values are.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ContactScores {
    /// Logits: contact when sigmoid(x) > 0.5, i.e. x > 0.
    Logits,
    /// Probabilities: contact when p > 0.5.
    Probabilities,
}

impl ContactScores {
    pub fn threshold(self) -> f32 {
        match self {
            ContactScores::Logits => 0.0,
            ContactScores::Probabilities => 0.5,
        }
    }
}

/// Ground-truth contact labels on the device.
#[derive(Clone, Copy, Debug)]
pub enum ContactLabels<'a> {
    /// f32 of the predictions' shape, 1.0 for contact (> 0.5 counts), e.g.
    /// the training targets.
    Dense(&'a Tensor),
    /// u32 of ceil(n / 4) words, each holding four u8 labels little-endian
    /// (non-zero = contact): the dataset's u8 contacts as `pack_contacts`
    /// lays them out, a quarter of the memory of `Dense`.
    PackedU8(&'a Tensor),
}

/// Packs u8 labels four to a u32, little-endian, zero-padded: the layout of
/// `ContactLabels::PackedU8`.
pub fn pack_contacts(labels: &[u8]) -> Vec<u32> {
    labels
        .chunks(4)
        .map(|c| {
            let mut b = [0u8; 4];
            b[..c.len()].copy_from_slice(c);
            u32::from_le_bytes(b)
        })
        .collect()
}

/// Uploads u8 labels packed for `ContactLabels::PackedU8`.
pub fn upload_contacts(ctx: &Arc<Context>, labels: &[u8]) -> Result<Tensor> {
    let words = pack_contacts(labels);
    let len = words.len();
    Tensor::from_u32(ctx, &words, &[len])
}

/// Records the counting kernel, adding (TP, FP, FN) of `pred` into the
/// first three u32 of `counts` (which the caller zeroes). Returns the number
/// of entries counted. No readback: `contact_counts` adds that.
pub fn record_contact_counts(
    pred: &Tensor,
    scores: ContactScores,
    labels: ContactLabels,
    counts: &Tensor,
) -> Result<u64> {
    const OP: &str = "contact_counts";
    pred.expect_dtype(OP, "pred", DType::F32)?;
    counts.expect_dtype(OP, "counts", DType::U32)?;
    if counts.numel() < 4 {
        return Err(shape_err(
            OP,
            format!("counts {:?} needs at least 4 u32", counts.shape()),
        ));
    }
    let n = pred.numel();
    let (gt, packed) = match labels {
        ContactLabels::Dense(t) => {
            t.expect_dtype(OP, "dense labels", DType::F32)?;
            if t.shape() != pred.shape() {
                return Err(shape_err(
                    OP,
                    format!(
                        "dense labels {:?} must have the shape of pred {:?}",
                        t.shape(),
                        pred.shape()
                    ),
                ));
            }
            (t, false)
        }
        ContactLabels::PackedU8(t) => {
            t.expect_dtype(OP, "packed labels", DType::U32)?;
            if t.numel() != n.div_ceil(4) {
                return Err(shape_err(
                    OP,
                    format!(
                        "packed labels {:?} must hold ceil({n} / 4) = {} u32 words for pred {:?}",
                        t.shape(),
                        n.div_ceil(4),
                        pred.shape()
                    ),
                ));
            }
            (t, true)
        }
    };
    let n32 = u32::try_from(n)
        .map_err(|_| shape_err(OP, format!("pred {:?} has too many entries", pred.shape())))?;
    if n == 0 {
        return Ok(0);
    }
    let ctx = pred.ctx();
    let n_vec4 = n32.div_ceil(4);
    let cap = match ctx.kind {
        AdapterKind::Cpu => MAX_WORKGROUPS_CPU,
        AdapterKind::Gpu => MAX_WORKGROUPS_GPU,
    };
    let n_vec16 = n32.div_ceil(16);
    let steps = if packed { n_vec16 } else { n_vec4 };
    let workgroups = steps.div_ceil(WG).min(cap);
    let label = format!("contact_counts pred {:?}", pred.shape());
    ctx.launch(&CONTACT_COUNTS)
        .label(&label)
        .constants(&[("GT_PACKED", packed as u32 as f64)])
        .params(&ContactParams {
            n: n32,
            n_vec4,
            n_vec16,
            threshold: scores.threshold(),
        })
        .bind(&[pred.buffer(), gt.buffer(), counts.buffer()])
        .grid(grid_1d(workgroups))?;
    Ok(n as u64)
}

/// Confusion counts of device predictions against device labels.
pub fn contact_counts(
    pred: &Tensor,
    scores: ContactScores,
    labels: ContactLabels,
) -> Result<ContactCounts> {
    let counts = Tensor::empty(pred.ctx(), &[4], DType::U32);
    counts.zero_();
    let entries = record_contact_counts(pred, scores, labels, &counts)?;
    if entries == 0 {
        return Ok(ContactCounts::default());
    }
    let c = counts.to_vec_u32()?;
    Ok(ContactCounts {
        true_positives: c[0] as u64,
        false_positives: c[1] as u64,
        false_negatives: c[2] as u64,
        entries,
    })
}

/// The same counts on the host (labels: non-zero = contact).
pub fn contact_counts_host(pred: &[f32], scores: ContactScores, labels: &[u8]) -> ContactCounts {
    assert_eq!(pred.len(), labels.len(), "one label per prediction");
    let threshold = scores.threshold();
    let mut c = ContactCounts {
        entries: pred.len() as u64,
        ..Default::default()
    };
    for (&p, &g) in pred.iter().zip(labels) {
        let (p, g) = (p > threshold, g != 0);
        c.true_positives += (p && g) as u64;
        c.false_positives += (p && !g) as u64;
        c.false_negatives += (!p && g) as u64;
    }
    c
}

/// Micro-averaged contact metrics over a split: `add` every batch, then
/// read precision, recall and F1.
#[derive(Clone, Copy, Debug)]
pub struct ContactMetrics {
    pub scores: ContactScores,
    pub counts: ContactCounts,
}

impl ContactMetrics {
    pub fn new(scores: ContactScores) -> ContactMetrics {
        ContactMetrics {
            scores,
            counts: ContactCounts::default(),
        }
    }

    /// Adds a batch on the device; returns the batch's own counts.
    pub fn add(&mut self, pred: &Tensor, labels: ContactLabels) -> Result<ContactCounts> {
        let c = contact_counts(pred, self.scores, labels)?;
        self.counts += c;
        Ok(c)
    }

    /// Adds a batch on the host; returns the batch's own counts.
    pub fn add_host(&mut self, pred: &[f32], labels: &[u8]) -> ContactCounts {
        let c = contact_counts_host(pred, self.scores, labels);
        self.counts += c;
        c
    }

    pub fn precision(&self) -> f64 {
        self.counts.precision()
    }
    pub fn recall(&self) -> f64 {
        self.counts.recall()
    }
    pub fn f1(&self) -> f64 {
        self.counts.f1()
    }
}
