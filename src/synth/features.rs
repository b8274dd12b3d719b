//! The frozen feature maps standing in for DeiT-B/16 (image, 768) and CLIP
//! ViT-B/32 text (512) features.
//!
//! **Image.** A render of `IMAGE_SIZE`² RGB pixels is area-averaged into a
//! 16 × 16 grid of cells (768 = 16·16·3 values in [0, 1]), standardised with
//! fixed constants ((v − 0.5) / 0.25), multiplied by a fixed random matrix
//! W [768, 768] (entries N(0, 1/768), drawn once from `HostRng` seeded with
//! `IMAGE_SEED`) and squashed with tanh. Like a frozen ViT's CLS token it is
//! a fixed, deterministic, non-linear function of the whole image in which
//! every output mixes every location: object category (shape, colour), size,
//! position, scene appearance and — when drawn — the hand's pose and place.
//!
//! **Text.** The text is lower-cased and split on non-alphanumeric
//! characters; each word w maps to a unit vector (512 normals from `HostRng`
//! seeded with FNV-1a-64(w) ^ `TEXT_SEED`, L2-normalised); the text feature
//! is the L2-normalised mean. Like CLIP's text tower it is frozen and
//! deterministic, and it carries word identity: texts sharing the action verb
//! or the object noun share a component (cosine ≈ 1/3 for one shared word of
//! three), and unseen combinations of seen words get meaningful features,
//! which is what the task- and object-level splits test.

use crate::nn::HostRng;
use crate::render::Image;

/// Side of the square image the map reads.
pub const IMAGE_SIZE: u32 = 64;
/// Cells per side of the pooled grid.
pub const GRID: usize = 16;
pub const IMAGE_DIM: usize = GRID * GRID * 3;
pub const TEXT_DIM: usize = 512;
pub const IMAGE_SEED: u64 = 0x1A7E_7AC7_0000_0768;
pub const TEXT_SEED: u64 = 0x7E57_C11B_0000_0512;

/// The fixed random projection of the image map.
pub struct ImageFeatureMap {
    /// [768 out, 768 in], row-major.
    weights: Vec<f32>,
}

impl Default for ImageFeatureMap {
    fn default() -> Self {
        Self::new()
    }
}

impl ImageFeatureMap {
    pub fn new() -> ImageFeatureMap {
        let mut rng = HostRng::new(IMAGE_SEED);
        let std = 1.0 / (IMAGE_DIM as f64).sqrt();
        ImageFeatureMap {
            weights: rng.normal_vec(IMAGE_DIM * IMAGE_DIM, std),
        }
    }

    /// The 16×16×3 pooled, standardised grid of an RGB image whose sides
    /// are multiples of 16.
    pub fn pooled(image: &Image) -> anyhow::Result<Vec<f32>> {
        let (w, h) = (image.width as usize, image.height as usize);
        if image.channels != 3 || w % GRID != 0 || h % GRID != 0 || w == 0 || h == 0 {
            anyhow::bail!(
                "image feature map: needs an RGB image with sides a multiple of {GRID}, \
                 got {w}x{h} with {} channels",
                image.channels
            );
        }
        let (cw, ch) = (w / GRID, h / GRID);
        let mut out = vec![0.0f32; IMAGE_DIM];
        for y in 0..h {
            for x in 0..w {
                let cell = (y / ch) * GRID + x / cw;
                for c in 0..3 {
                    out[cell * 3 + c] += image.data[(y * w + x) * 3 + c] as f32;
                }
            }
        }
        let norm = 1.0 / (255.0 * (cw * ch) as f32);
        for v in &mut out {
            *v = (*v * norm - 0.5) / 0.25;
        }
        Ok(out)
    }

    /// The 768 features of `image`.
    pub fn features(&self, image: &Image) -> anyhow::Result<Vec<f32>> {
        let x = Self::pooled(image)?;
        Ok(self
            .weights
            .chunks(IMAGE_DIM)
            .map(|row| row.iter().zip(&x).map(|(w, v)| w * v).sum::<f32>().tanh())
            .collect())
    }
}

/// The unit vector of one word.
fn word_vector(word: &str) -> Vec<f64> {
    let mut rng = HostRng::new(crate::data::fnv1a64(word.as_bytes()) ^ TEXT_SEED);
    let v: Vec<f64> = (0..TEXT_DIM).map(|_| rng.normal()).collect();
    let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    v.into_iter().map(|x| x / n).collect()
}

/// The 512 text features of `text`; errors on a text without words.
pub fn text_features(text: &str) -> anyhow::Result<Vec<f32>> {
    let lower = text.to_lowercase();
    let words: Vec<&str> = lower
        .split(|c: char| !c.is_alphanumeric())
        .filter(|w| !w.is_empty())
        .collect();
    if words.is_empty() {
        anyhow::bail!("text features: {text:?} has no words");
    }
    let mut sum = vec![0.0f64; TEXT_DIM];
    for w in &words {
        for (s, v) in sum.iter_mut().zip(word_vector(w)) {
            *s += v;
        }
    }
    let n = sum.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-12);
    Ok(sum.into_iter().map(|x| (x / n) as f32).collect())
}
