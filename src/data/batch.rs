//! Host batches of clips, ready to upload as tensors, and an iterator over
//! a split in a seeded shuffled order.

use super::dataset::ClipColumns;
use super::shuffle::shuffle;
use super::{ClipLabels, FeatureDims};

/// B clips gathered into row-major f32 arrays (contacts as 0.0 / 1.0, the
/// form the BCE loss and the dense metrics take).
#[derive(Clone, Debug, PartialEq)]
pub struct ClipBatch {
    /// Dataset indices of the clips, in batch order.
    pub clips: Vec<u32>,
    pub frames: usize,
    pub dims: FeatureDims,
    /// [B, T, pose]
    pub trajectory: Vec<f32>,
    /// [B, T, pose] in raw units, kept by `Normalizer::batch` when it
    /// standardises `trajectory` (what skinning the true hand needs); None
    /// while `trajectory` is itself raw.
    pub raw_trajectory: Option<Vec<f32>>,
    /// [B, T, vertices]
    pub contacts: Vec<f32>,
    /// [B, T, 3]
    pub contact_points: Vec<f32>,
    /// `[B·T]`: whether the frame's contact point is given. A dataset
    /// clip's frames with a contact vertex (`known_contacts`); a user's
    /// clip (`predict`) gives its one point on every frame.
    pub contact_known: Vec<bool>,
    /// [B, image] each.
    pub image_features: Vec<f32>,
    pub image_features_nohand: Vec<f32>,
    pub goal_features: Vec<f32>,
    pub goal_features_nohand: Vec<f32>,
    /// [B, text]
    pub text_features: Vec<f32>,
    /// `[B]`
    pub labels: Vec<ClipLabels>,
    /// `[B]`
    pub hand_visible: Vec<bool>,
    /// [B, T, image]: each frame's own hand-visible features, or empty when
    /// the data has none (`ClipColumns::frame_features`).
    pub frame_features: Vec<f32>,
}

/// Per frame of `contacts` ([N·vertices] 0/1 labels): whether any vertex
/// is in contact, which is when a dataset frame has a contact point.
pub fn known_contacts(contacts: &[f32], vertices: usize) -> Vec<bool> {
    contacts
        .chunks_exact(vertices.max(1))
        .map(|row| row.iter().any(|&c| c > 0.5))
        .collect()
}

impl ClipBatch {
    pub(crate) fn gather(src: &ClipColumns, clips: &[u32]) -> ClipBatch {
        let (t, d) = (src.frames, src.dims);
        let take = |v: &[f32], w: usize| -> Vec<f32> {
            let mut out = Vec::with_capacity(clips.len() * w);
            for &c in clips {
                let c = c as usize;
                out.extend_from_slice(&v[c * w..(c + 1) * w]);
            }
            out
        };
        let nv = t * d.vertices;
        let mut contacts = Vec::with_capacity(clips.len() * nv);
        for &c in clips {
            let c = c as usize;
            contacts.extend(src.contacts[c * nv..(c + 1) * nv].iter().map(|&v| v as f32));
        }
        ClipBatch {
            clips: clips.to_vec(),
            frames: t,
            dims: d,
            trajectory: take(&src.trajectory, t * d.pose),
            raw_trajectory: None,
            contact_known: known_contacts(&contacts, d.vertices),
            contacts,
            contact_points: take(&src.contact_points, t * 3),
            image_features: take(&src.image_features, d.image),
            image_features_nohand: take(&src.image_features_nohand, d.image),
            goal_features: take(&src.goal_features, d.image),
            goal_features_nohand: take(&src.goal_features_nohand, d.image),
            text_features: take(&src.text_features, d.text),
            labels: clips.iter().map(|&c| src.labels[c as usize]).collect(),
            hand_visible: clips
                .iter()
                .map(|&c| src.hand_visible[c as usize])
                .collect(),
            frame_features: if src.has_frame_features() {
                take(&src.frame_features, t * d.image)
            } else {
                Vec::new()
            },
        }
    }

    pub fn len(&self) -> usize {
        self.clips.len()
    }

    /// The trajectory in raw units (`raw_trajectory`, else `trajectory`).
    pub fn raw_trajectory(&self) -> &[f32] {
        self.raw_trajectory.as_deref().unwrap_or(&self.trajectory)
    }

    pub fn is_empty(&self) -> bool {
        self.clips.is_empty()
    }

    pub fn trajectory_shape(&self) -> [usize; 3] {
        [self.len(), self.frames, self.dims.pose]
    }

    pub fn contacts_shape(&self) -> [usize; 3] {
        [self.len(), self.frames, self.dims.vertices]
    }

    pub fn contact_points_shape(&self) -> [usize; 3] {
        [self.len(), self.frames, 3]
    }

    /// Shape of each of the four image-feature arrays.
    pub fn image_shape(&self) -> [usize; 2] {
        [self.len(), self.dims.image]
    }

    /// Shape of `frame_features` when the batch has them.
    pub fn frame_image_shape(&self) -> [usize; 3] {
        [self.len(), self.frames, self.dims.image]
    }

    pub fn has_frame_features(&self) -> bool {
        !self.frame_features.is_empty()
    }

    pub fn text_shape(&self) -> [usize; 2] {
        [self.len(), self.dims.text]
    }
}

/// Iterator over batches of a clip list; see `Dataset::batches`.
pub struct Batches<'a> {
    src: &'a ClipColumns,
    order: Vec<u32>,
    batch_size: usize,
    next: usize,
    drop_last: bool,
}

impl<'a> Batches<'a> {
    pub(crate) fn new(
        src: &'a ClipColumns,
        clips: &[u32],
        batch_size: usize,
        shuffle_seed: Option<u64>,
        drop_last: bool,
    ) -> Batches<'a> {
        assert!(batch_size > 0, "batch size must be positive");
        if let Some(&bad) = clips.iter().find(|&&c| c as usize >= src.len()) {
            panic!("clip {bad} is out of range ({} clips)", src.len());
        }
        let mut order = clips.to_vec();
        if let Some(seed) = shuffle_seed {
            shuffle(&mut order, seed);
        }
        Batches {
            src,
            order,
            batch_size,
            next: 0,
            drop_last,
        }
    }

    /// Batches this iterator yields in all.
    pub fn num_batches(&self) -> usize {
        if self.drop_last {
            self.order.len() / self.batch_size
        } else {
            self.order.len().div_ceil(self.batch_size)
        }
    }
}

impl Iterator for Batches<'_> {
    type Item = ClipBatch;

    fn next(&mut self) -> Option<ClipBatch> {
        let rest = self.order.len() - self.next;
        if rest == 0 || (self.drop_last && rest < self.batch_size) {
            return None;
        }
        let end = self.next + rest.min(self.batch_size);
        let batch = ClipBatch::gather(self.src, &self.order[self.next..end]);
        self.next = end;
        Some(batch)
    }
}
