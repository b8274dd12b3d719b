//! Backward of batched matmul with bias and activation, by the definition:
//! every product a[i,k]·b[k,j] that fed output (i, j) sends g·act'·b back
//! to a and g·act'·a back to b. f64 throughout; `forward_f64` is the
//! matching forward for finite-difference checks.

/// Shapes of a batched product: `batch` matrices (an operand with no batch
/// axes is shared), op(a) is [m, k], op(b) is [k, n].
#[derive(Clone, Copy, Debug)]
pub struct Dims {
    pub batch: usize,
    pub m: usize,
    pub k: usize,
    pub n: usize,
    pub trans_a: bool,
    pub trans_b: bool,
    pub a_batched: bool,
    pub b_batched: bool,
}

impl Dims {
    fn a_at(&self, bt: usize, i: usize, k: usize) -> usize {
        let base = if self.a_batched {
            bt * self.m * self.k
        } else {
            0
        };
        base + if self.trans_a {
            k * self.m + i
        } else {
            i * self.k + k
        }
    }
    fn b_at(&self, bt: usize, k: usize, j: usize) -> usize {
        let base = if self.b_batched {
            bt * self.k * self.n
        } else {
            0
        };
        base + if self.trans_b {
            j * self.k + k
        } else {
            k * self.n + j
        }
    }
}

fn act(name: &str, z: f64) -> (f64, f64) {
    let s = 1.0 / (1.0 + (-z).exp());
    match name {
        "none" => (z, 1.0),
        "relu" => (z.max(0.0), (z > 0.0) as i32 as f64),
        "sigmoid" => (s, s * (1.0 - s)),
        "tanh" => (z.tanh(), 1.0 - z.tanh().powi(2)),
        "gelu" => {
            let c = (2.0 / std::f64::consts::PI).sqrt();
            let t = (c * (z + 0.044715 * z.powi(3))).tanh();
            (
                0.5 * z * (1.0 + t),
                crate::elementwise::unary_derivative("gelu", z, 0.0),
            )
        }
        _ => panic!("reference: unknown activation {name}"),
    }
}

fn pre_activation(
    a: &[f64],
    b: &[f64],
    bias: Option<&[f64]>,
    d: &Dims,
    bt: usize,
    i: usize,
    j: usize,
) -> f64 {
    let mut z = bias.map_or(0.0, |b| b[j]);
    for k in 0..d.k {
        z += a[d.a_at(bt, i, k)] * b[d.b_at(bt, k, j)];
    }
    z
}

pub fn forward_f64(
    a: &[f64],
    b: &[f64],
    bias: Option<&[f64]>,
    d: &Dims,
    activation: &str,
) -> Vec<f64> {
    let mut out = Vec::with_capacity(d.batch * d.m * d.n);
    for bt in 0..d.batch {
        for i in 0..d.m {
            for j in 0..d.n {
                out.push(act(activation, pre_activation(a, b, bias, d, bt, i, j)).0);
            }
        }
    }
    out
}

/// (da, db, dbias) for the upstream gradient g of the output [batch, m, n].
pub fn backward(
    a: &[f32],
    b: &[f32],
    bias: Option<&[f32]>,
    g: &[f32],
    d: &Dims,
    activation: &str,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let a: Vec<f64> = a.iter().map(|&v| v as f64).collect();
    let b64: Vec<f64> = b.iter().map(|&v| v as f64).collect();
    let bias: Option<Vec<f64>> = bias.map(|x| x.iter().map(|&v| v as f64).collect());
    let mut da = vec![0f64; a.len()];
    let mut db = vec![0f64; b64.len()];
    let mut dbias = vec![0f64; d.n];
    for bt in 0..d.batch {
        for i in 0..d.m {
            for j in 0..d.n {
                let z = pre_activation(&a, &b64, bias.as_deref(), d, bt, i, j);
                let gz = g[(bt * d.m + i) * d.n + j] as f64 * act(activation, z).1;
                dbias[j] += gz;
                for k in 0..d.k {
                    da[d.a_at(bt, i, k)] += gz * b64[d.b_at(bt, k, j)];
                    db[d.b_at(bt, k, j)] += gz * a[d.a_at(bt, i, k)];
                }
            }
        }
    }
    let f = |v: Vec<f64>| v.into_iter().map(|x| x as f32).collect();
    (f(da), f(db), f(dbias))
}
