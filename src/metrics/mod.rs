//! Evaluation metrics of SPEC §6 (the columns of the paper's Table 1):
//! MPJPE and PA-MPJPE in cm over the 21 keypoints (`pose`), and contact
//! precision/recall/F1 micro-averaged over frame × vertex entries
//! (`contact`). The reductions over many entries run on the device
//! (`kernels/metrics.wgsl`); the per-clip 3×3 SVD of the Procrustes
//! alignment runs on the host (`svd3`, `procrustes`). Both accumulators
//! also have host paths for data that is already on the host.

use std::sync::Arc;

use serde::Serialize;

use crate::ops::BenchCase;
use crate::runtime::{Context, DType, Result, Tensor};

pub mod contact;
pub mod pose;
pub mod procrustes;
pub mod svd3;

pub use contact::{
    contact_counts, contact_counts_host, pack_contacts, record_contact_counts, upload_contacts,
    ContactCounts, ContactLabels, ContactMetrics, ContactScores,
};
pub use pose::{pose_errors, pose_errors_host, PoseErrors, PoseMetrics};
pub use procrustes::{fit_similarity, umeyama, Moments, Similarity};

pub(crate) const SOURCE: crate::runtime::Source = crate::kernel_source!("metrics.wgsl");

/// This module's kernels, for the layout test.
pub(crate) const KERNELS: &[crate::runtime::KernelInfo] = &[
    contact::CONTACT_COUNTS.info(),
    pose::CLIP_MOMENTS.info(),
    pose::JOINT_ERRORS.info(),
];

/// The figures of one evaluated split, as `metrics.json` stores them.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct MetricsSummary {
    pub clips: usize,
    pub mpjpe_cm: f64,
    pub pa_mpjpe_cm: f64,
    pub contact_precision: f64,
    pub contact_recall: f64,
    pub contact_f1: f64,
    pub contact_counts: ContactCounts,
}

impl MetricsSummary {
    pub fn new(pose: &PoseMetrics, contact: &ContactMetrics) -> MetricsSummary {
        MetricsSummary {
            clips: pose.clips(),
            mpjpe_cm: pose.mpjpe_cm(),
            pa_mpjpe_cm: pose.pa_mpjpe_cm(),
            contact_precision: contact.precision(),
            contact_recall: contact.recall(),
            contact_f1: contact.f1(),
            contact_counts: contact.counts,
        }
    }
}

/// Benchmark cases at a paper-sized evaluation batch: 512 clips × 30 frames
/// (contact counts over 778 vertices with packed u8 labels; pose errors over
/// 21 keypoints, which includes the host SVDs and two readbacks).
pub fn bench_cases(ctx: &Arc<Context>) -> Result<Vec<BenchCase>> {
    let (clips, frames) = (512, 30);
    let n = clips * frames * 778;
    let logits: Vec<f32> = (0..n)
        .map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.2)
        .collect();
    let labels: Vec<u8> = (0..n).map(|i| ((i * 104729) % 5 == 0) as u8).collect();
    let pred = Tensor::from_slice(ctx, &logits, &[clips, frames, 778])?;
    let packed = upload_contacts(ctx, &labels)?;
    let counts = Tensor::empty(ctx, &[4], DType::U32);
    let contact = BenchCase {
        name: "metrics/contact_counts".into(),
        shape: vec![clips, frames, 778],
        flops: None,
        bytes: None,
        run: Box::new(move || {
            counts.zero_();
            contact::record_contact_counts(
                &pred,
                ContactScores::Logits,
                ContactLabels::PackedU8(&packed),
                &counts,
            )
            .map(|_| ())
        }),
    };
    let kp = clips * frames * 21 * 3;
    let a: Vec<f32> = (0..kp).map(|i| ((i * 31) % 97) as f32 * 1e-3).collect();
    let b: Vec<f32> = (0..kp).map(|i| ((i * 17) % 89) as f32 * 1e-3).collect();
    let shape = [clips, frames, 21, 3];
    let (pred_kp, gt_kp) = (
        Tensor::from_slice(ctx, &a, &shape)?,
        Tensor::from_slice(ctx, &b, &shape)?,
    );
    let pose = BenchCase {
        name: "metrics/pose_errors".into(),
        shape: shape.to_vec(),
        flops: None,
        bytes: None,
        run: Box::new(move || pose_errors(&pred_kp, &gt_kp).map(|_| ())),
    };
    Ok(vec![contact, pose])
}
