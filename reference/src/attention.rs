//! Scaled-dot-product attention, in f64, the obvious way: the full score
//! matrix S = scale * Q K^T + mask, a row softmax, then P V.
//!
//! Conventions shared with the GPU op: q is [bh, tq, d], k [bh, tk, d],
//! v [bh, tk, dv] (bh = all leading axes flattened), the additive mask is
//! [mb, tq, tk] where mb divides bh and mask slice b / (bh / mb) applies to
//! slice b. lse is the natural log of the row sum of exp(S). A row whose
//! scores are all -inf gives out = 0 and lse = +inf.

pub struct Shapes {
    pub bh: usize,
    pub tq: usize,
    pub tk: usize,
    pub d: usize,
    pub dv: usize,
}

/// Returns (out [bh, tq, dv], lse [bh, tq]).
pub fn attention(
    q: &[f32],
    k: &[f32],
    v: &[f32],
    mask: Option<(&[f32], usize)>,
    s: &Shapes,
    scale: f64,
) -> (Vec<f32>, Vec<f32>) {
    assert_eq!(q.len(), s.bh * s.tq * s.d);
    assert_eq!(k.len(), s.bh * s.tk * s.d);
    assert_eq!(v.len(), s.bh * s.tk * s.dv);
    if let Some((m, mb)) = mask {
        assert!(mb > 0 && s.bh.is_multiple_of(mb) && m.len() == mb * s.tq * s.tk);
    }
    let mut out = vec![0f32; s.bh * s.tq * s.dv];
    let mut lse = vec![0f32; s.bh * s.tq];
    for b in 0..s.bh {
        // The whole score matrix of this slice.
        let mut scores = vec![vec![0f64; s.tk]; s.tq];
        for (i, row) in scores.iter_mut().enumerate() {
            for (j, score) in row.iter_mut().enumerate() {
                let mut dot = 0f64;
                for c in 0..s.d {
                    dot += q[(b * s.tq + i) * s.d + c] as f64 * k[(b * s.tk + j) * s.d + c] as f64;
                }
                *score = scale * dot;
                if let Some((m, mb)) = mask {
                    let slice = b / (s.bh / mb);
                    *score += m[(slice * s.tq + i) * s.tk + j] as f64;
                }
            }
        }
        for (i, row) in scores.iter().enumerate() {
            let max = row.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            if max == f64::NEG_INFINITY {
                lse[b * s.tq + i] = f32::INFINITY;
                continue; // out stays 0
            }
            let weights: Vec<f64> = row.iter().map(|&x| (x - max).exp()).collect();
            let sum: f64 = weights.iter().sum();
            lse[b * s.tq + i] = (max + sum.ln()) as f32;
            for c in 0..s.dv {
                let mut o = 0f64;
                for (j, w) in weights.iter().enumerate() {
                    o += w / sum * v[(b * s.tk + j) * s.dv + c] as f64;
                }
                out[(b * s.tq + i) * s.dv + c] = o as f32;
            }
        }
    }
    (out, lse)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_keys_by_hand() {
        // q = [1], keys [0] and [ln 3]: scores 0 and ln 3, weights 1/4, 3/4.
        let s = Shapes {
            bh: 1,
            tq: 1,
            tk: 2,
            d: 1,
            dv: 2,
        };
        let (out, lse) = attention(
            &[1.0],
            &[0.0, 3f32.ln()],
            &[4.0, 0.0, 0.0, 8.0],
            None,
            &s,
            1.0,
        );
        let want = [1.0, 6.0];
        assert!(
            out.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-6),
            "{out:?}"
        );
        assert!((lse[0] - 4f32.ln()).abs() < 1e-6);
    }

    #[test]
    fn masked_keys_and_dead_rows() {
        let s = Shapes {
            bh: 1,
            tq: 2,
            tk: 2,
            d: 1,
            dv: 1,
        };
        let inf = f32::NEG_INFINITY;
        // Row 0 sees only key 1; row 1 sees nothing.
        let mask = [inf, 0.0, inf, inf];
        let (out, lse) = attention(
            &[1.0, 1.0],
            &[5.0, 2.0],
            &[10.0, 20.0],
            Some((&mask, 1)),
            &s,
            0.5,
        );
        assert_eq!(out, vec![20.0, 0.0]);
        assert_eq!(lse, vec![1.0, f32::INFINITY]);
    }
}
