//! Shape ops against the reference: every axis of ranks 1..5 (6 for permute),
//! awkward sizes, f32 and u32 data, and the errors for bad arguments.
//! Copies are exact, so the tolerance is zero.

mod common;

use common::{ctx, rand_vec};
use latentact::ops::shape::{
    concat, embedding, gather, gather_host, index_select, permute, repeat, slice, transpose,
};
use latentact::{DType, Tensor};
use latentact_reference::shape as reference;

/// Awkward shapes of each rank (none a multiple of 4 in every axis, so both the
/// scalar and the vector copy paths are hit, plus some that vectorise).
const SHAPES: &[&[usize]] = &[
    &[1],
    &[7],
    &[17],
    &[3, 5],
    &[1, 33],
    &[4, 8],
    &[2, 3, 4],
    &[5, 1, 7],
    &[3, 4, 8],
    &[2, 3, 1, 5],
    &[3, 2, 4, 4],
    &[2, 3, 2, 1, 3],
    &[2, 1, 3, 2, 4],
];

/// Shapes whose copies mostly take the grid kernels (an innermost run of at
/// least 16 words or vectors after merging, at most 3 axes), awkward and
/// vector-aligned alike.
const LONG_ROW_SHAPES: &[&[usize]] = &[&[70], &[19, 37], &[3, 5, 41], &[2, 3, 64], &[2, 17, 3, 16]];

fn numel(s: &[usize]) -> usize {
    s.iter().product()
}

fn f32_data(shape: &[usize], seed: u64) -> Vec<f32> {
    rand_vec(numel(shape), seed)
}

/// Distinct words, so a misplaced element is always visible.
fn u32_data(shape: &[usize], seed: u32) -> Vec<u32> {
    (0..numel(shape) as u32)
        .map(|i| i.wrapping_mul(2654435761) ^ seed)
        .collect()
}

fn all_perms(n: usize) -> Vec<Vec<usize>> {
    if n == 0 {
        return vec![vec![]];
    }
    let mut out = Vec::new();
    for p in all_perms(n - 1) {
        for pos in 0..n {
            let mut q = p.clone();
            q.insert(pos, n - 1);
            out.push(q);
        }
    }
    out
}

#[track_caller]
fn check_f32(what: &str, got: &Tensor, want: (Vec<f32>, Vec<usize>)) {
    assert_eq!(got.shape(), &want.1[..], "{what}: shape");
    assert_eq!(got.dtype(), DType::F32, "{what}: dtype");
    let g = got.to_vec().unwrap();
    // Bit-exact: copies must not touch the values.
    let gb: Vec<u32> = g.iter().map(|v| v.to_bits()).collect();
    let wb: Vec<u32> = want.0.iter().map(|v| v.to_bits()).collect();
    assert_eq!(gb, wb, "{what}: values");
}

#[track_caller]
fn check_u32(what: &str, got: &Tensor, want: (Vec<u32>, Vec<usize>)) {
    assert_eq!(got.shape(), &want.1[..], "{what}: shape");
    assert_eq!(got.dtype(), DType::U32, "{what}: dtype");
    assert_eq!(got.to_vec_u32().unwrap(), want.0, "{what}: values");
}

#[test]
fn permute_every_permutation_matches_reference() {
    let ctx = ctx();
    for (k, &shape) in SHAPES.iter().enumerate() {
        let x = f32_data(shape, k as u64);
        let t = Tensor::from_slice(&ctx, &x, shape).unwrap();
        let perms = all_perms(shape.len());
        // Rank 5 has 120 permutations: every 7th keeps the test quick.
        let step = if perms.len() > 24 { 7 } else { 1 };
        for perm in perms.iter().step_by(step) {
            let got = permute(&t, perm).unwrap();
            check_f32(
                &format!("permute {shape:?} {perm:?}"),
                &got,
                reference::permute(&x, shape, perm),
            );
        }
    }
}

/// Every op that is a strided copy, on the shapes that take the grid
/// kernels: permutes, slices of every axis, concat along every axis and
/// repeats that wrap the inner and the outer axes.
#[test]
fn grid_copies_match_reference() {
    let ctx = ctx();
    for (k, &shape) in LONG_ROW_SHAPES.iter().enumerate() {
        let x = f32_data(shape, 700 + k as u64);
        let t = Tensor::from_slice(&ctx, &x, shape).unwrap();
        for perm in all_perms(shape.len()) {
            check_f32(
                &format!("permute {shape:?} {perm:?}"),
                &permute(&t, &perm).unwrap(),
                reference::permute(&x, shape, &perm),
            );
        }
        for axis in 0..shape.len() {
            let n = shape[axis];
            for (s, e) in [(1, n), (0, n - 1), (n / 3, n - n / 3)] {
                check_f32(
                    &format!("slice {shape:?} axis {axis} {s}..{e}"),
                    &slice(&t, axis, s, e).unwrap(),
                    reference::slice(&x, shape, axis, s, e),
                );
            }
            let mut other = shape.to_vec();
            other[axis] = 3;
            let y = f32_data(&other, 800 + k as u64);
            let u = Tensor::from_slice(&ctx, &y, &other).unwrap();
            check_f32(
                &format!("concat {shape:?} and {other:?} axis {axis}"),
                &concat(&[&t, &u], axis).unwrap(),
                reference::concat(&[(&x[..], shape), (&y[..], &other[..])], axis),
            );
        }
        let mut reps = vec![1; shape.len()];
        reps[0] = 2;
        *reps.last_mut().unwrap() = 2;
        check_f32(
            &format!("repeat {shape:?} {reps:?}"),
            &repeat(&t, &reps).unwrap(),
            reference::repeat(&x, shape, &reps),
        );
    }
    let shape = [3, 20];
    let x = u32_data(&shape, 9);
    let t = Tensor::from_u32(&ctx, &x, &shape).unwrap();
    check_u32(
        "permute u32 [3, 20]",
        &permute(&t, &[1, 0]).unwrap(),
        reference::permute(&x, &shape, &[1, 0]),
    );
}

#[test]
fn permute_rank6_and_u32() {
    let ctx = ctx();
    let shape = [2, 3, 1, 2, 5, 3];
    let x = u32_data(&shape, 7);
    let t = Tensor::from_u32(&ctx, &x, &shape).unwrap();
    for perm in [
        [5, 4, 3, 2, 1, 0],
        [1, 0, 3, 2, 5, 4],
        [0, 2, 4, 1, 3, 5],
        [3, 5, 0, 4, 2, 1],
    ] {
        let got = permute(&t, &perm).unwrap();
        check_u32(
            &format!("permute {shape:?} {perm:?}"),
            &got,
            reference::permute(&x, &shape, &perm),
        );
    }
    // The attention layout change the bench measures, at a small size.
    let shape = [5, 3, 12];
    let x = f32_data(&shape, 8);
    let t = Tensor::from_slice(&ctx, &x, &shape).unwrap();
    check_f32(
        "permute [5,3,12] [1,0,2]",
        &permute(&t, &[1, 0, 2]).unwrap(),
        reference::permute(&x, &shape, &[1, 0, 2]),
    );
}

#[test]
fn transpose_every_axis_pair() {
    let ctx = ctx();
    for &shape in &[&[3usize, 5][..], &[2, 3, 4], &[2, 3, 1, 5]] {
        let x = f32_data(shape, 11);
        let t = Tensor::from_slice(&ctx, &x, shape).unwrap();
        for d0 in 0..shape.len() {
            for d1 in 0..shape.len() {
                let mut perm: Vec<usize> = (0..shape.len()).collect();
                perm.swap(d0, d1);
                check_f32(
                    &format!("transpose {shape:?} {d0},{d1}"),
                    &transpose(&t, d0, d1).unwrap(),
                    reference::permute(&x, shape, &perm),
                );
            }
        }
    }
}

#[test]
fn slice_every_axis_matches_reference() {
    let ctx = ctx();
    for (k, &shape) in SHAPES.iter().enumerate() {
        let x = f32_data(shape, 100 + k as u64);
        let t = Tensor::from_slice(&ctx, &x, shape).unwrap();
        for axis in 0..shape.len() {
            let n = shape[axis];
            let mut ranges = vec![(0, n), (n / 2, n), (0, n.div_ceil(2))];
            if n > 2 {
                ranges.push((1, n - 1));
            }
            ranges.push((n, n)); // empty
            for (s, e) in ranges {
                let got = slice(&t, axis, s, e).unwrap();
                check_f32(
                    &format!("slice {shape:?} axis {axis} {s}..{e}"),
                    &got,
                    reference::slice(&x, shape, axis, s, e),
                );
            }
        }
    }
    let shape = [3, 4, 5];
    let x = u32_data(&shape, 3);
    let t = Tensor::from_u32(&ctx, &x, &shape).unwrap();
    check_u32(
        "slice u32",
        &slice(&t, 2, 1, 4).unwrap(),
        reference::slice(&x, &shape, 2, 1, 4),
    );
}

#[test]
fn repeat_matches_reference() {
    let ctx = ctx();
    let cases: &[(&[usize], &[usize])] = &[
        (&[1], &[5]),
        (&[7], &[3]),
        (&[7], &[2, 1]),
        (&[3, 5], &[2, 3]),
        (&[3, 5], &[1, 1]),
        (&[4, 8], &[1, 3]),
        (&[2, 3, 4], &[3, 1, 2]),
        (&[2, 3, 4], &[2, 1, 1, 1]),
        (&[5, 1, 7], &[1, 4, 1]),
        (&[2, 3, 1, 5], &[2, 1, 3, 2]),
        (&[2, 1, 3, 2, 4], &[1, 2, 1, 3, 1]),
        (&[3, 2], &[0, 2]),
    ];
    for (k, &(shape, reps)) in cases.iter().enumerate() {
        let x = f32_data(shape, 200 + k as u64);
        let t = Tensor::from_slice(&ctx, &x, shape).unwrap();
        check_f32(
            &format!("repeat {shape:?} {reps:?}"),
            &repeat(&t, reps).unwrap(),
            reference::repeat(&x, shape, reps),
        );
    }
    let x = u32_data(&[3, 2], 5);
    let t = Tensor::from_u32(&ctx, &x, &[3, 2]).unwrap();
    check_u32(
        "repeat u32",
        &repeat(&t, &[2, 2]).unwrap(),
        reference::repeat(&x, &[3, 2], &[2, 2]),
    );
}

#[test]
fn concat_every_axis_matches_reference() {
    let ctx = ctx();
    for (k, &shape) in SHAPES.iter().enumerate() {
        for axis in 0..shape.len() {
            // Three inputs with sizes n, 1 and 0 (an empty one) along the axis,
            // then two with 5 and 3.
            for sizes in [&[shape[axis], 1, 0][..], &[5, 3]] {
                let shapes: Vec<Vec<usize>> = sizes
                    .iter()
                    .map(|&n| {
                        let mut s = shape.to_vec();
                        s[axis] = n;
                        s
                    })
                    .collect();
                let datas: Vec<Vec<f32>> = shapes
                    .iter()
                    .enumerate()
                    .map(|(i, s)| f32_data(s, (300 + 10 * k + i) as u64))
                    .collect();
                let ts: Vec<Tensor> = datas
                    .iter()
                    .zip(&shapes)
                    .map(|(d, s)| Tensor::from_slice(&ctx, d, s).unwrap())
                    .collect();
                let refs: Vec<&Tensor> = ts.iter().collect();
                let parts: Vec<(&[f32], &[usize])> = datas
                    .iter()
                    .zip(&shapes)
                    .map(|(d, s)| (&d[..], &s[..]))
                    .collect();
                check_f32(
                    &format!("concat {shapes:?} axis {axis}"),
                    &concat(&refs, axis).unwrap(),
                    reference::concat(&parts, axis),
                );
            }
        }
    }
    let a = u32_data(&[2, 3], 1);
    let b = u32_data(&[2, 5], 2);
    let ta = Tensor::from_u32(&ctx, &a, &[2, 3]).unwrap();
    let tb = Tensor::from_u32(&ctx, &b, &[2, 5]).unwrap();
    check_u32(
        "concat u32",
        &concat(&[&ta, &tb], 1).unwrap(),
        reference::concat(&[(&a[..], &[2, 3][..]), (&b[..], &[2, 5][..])], 1),
    );
}

#[test]
fn gather_every_axis_matches_reference() {
    let ctx = ctx();
    for (k, &shape) in SHAPES.iter().enumerate() {
        let x = f32_data(shape, 400 + k as u64);
        let t = Tensor::from_slice(&ctx, &x, shape).unwrap();
        for axis in 0..shape.len() {
            let n = shape[axis] as u32;
            // 1-D with repeats, 2-D, and a scalar index (drops the axis).
            let cases: Vec<(Vec<u32>, Vec<usize>)> = vec![
                ((0..5).map(|i| (i * 3 + 1) % n).collect(), vec![5]),
                ((0..6).map(|i| (n - 1 + i * 2) % n).collect(), vec![2, 3]),
                (vec![n - 1], vec![]),
            ];
            for (idx, ishape) in cases {
                let want = reference::gather(&x, shape, axis, &idx, &ishape);
                let it = Tensor::from_u32(&ctx, &idx, &ishape).unwrap();
                check_f32(
                    &format!("gather {shape:?} axis {axis} idx {ishape:?}"),
                    &gather(&t, axis, &it).unwrap(),
                    want.clone(),
                );
                check_f32(
                    &format!("gather_host {shape:?} axis {axis} idx {ishape:?}"),
                    &gather_host(&t, axis, &idx, &ishape).unwrap(),
                    want,
                );
            }
        }
    }
    let x = u32_data(&[4, 3, 2], 9);
    let t = Tensor::from_u32(&ctx, &x, &[4, 3, 2]).unwrap();
    let idx = [2u32, 2, 0];
    let it = Tensor::from_u32(&ctx, &idx, &[3]).unwrap();
    check_u32(
        "index_select u32",
        &index_select(&t, 1, &it).unwrap(),
        reference::gather(&x, &[4, 3, 2], 1, &idx, &[3]),
    );
}

#[test]
fn embedding_matches_reference() {
    let ctx = ctx();
    let (vocab, dim) = (33, 17);
    let table = f32_data(&[vocab, dim], 500);
    let tt = Tensor::from_slice(&ctx, &table, &[vocab, dim]).unwrap();
    for ishape in [&[1usize][..], &[7], &[3, 5], &[2, 3, 2]] {
        let idx: Vec<u32> = (0..numel(ishape) as u32)
            .map(|i| (i * 11 + 4) % 33)
            .collect();
        let it = Tensor::from_u32(&ctx, &idx, ishape).unwrap();
        check_f32(
            &format!("embedding [{vocab},{dim}] idx {ishape:?}"),
            &embedding(&tt, &it).unwrap(),
            reference::embedding(&table, vocab, dim, &idx, ishape),
        );
    }
}

#[test]
fn device_indices_out_of_range_are_clamped() {
    let ctx = ctx();
    let x = f32_data(&[4, 3], 600);
    let t = Tensor::from_slice(&ctx, &x, &[4, 3]).unwrap();
    let it = Tensor::from_u32(&ctx, &[9, 0], &[2]).unwrap();
    let got = gather(&t, 0, &it).unwrap().to_vec().unwrap();
    let mut want = x[9..12].to_vec(); // row 3, the last one
    want.extend_from_slice(&x[0..3]);
    assert_eq!(got, want);
}

#[track_caller]
fn expect_err<T: std::fmt::Debug>(r: latentact::Result<T>, needles: &[&str]) {
    let msg = r.expect_err("expected an error").to_string();
    for n in needles {
        assert!(msg.contains(n), "error {msg:?} should mention {n:?}");
    }
}

#[test]
fn bad_arguments_give_errors_naming_the_shapes() {
    let ctx = ctx();
    let x = Tensor::from_slice(&ctx, &f32_data(&[2, 3, 4], 1), &[2, 3, 4]).unwrap();
    let y = Tensor::from_slice(&ctx, &f32_data(&[2, 5, 4], 2), &[2, 5, 4]).unwrap();
    let z = Tensor::from_slice(&ctx, &f32_data(&[2, 3], 3), &[2, 3]).unwrap();
    let u = Tensor::from_u32(&ctx, &[0; 24], &[2, 3, 4]).unwrap();
    let fidx = Tensor::from_slice(&ctx, &[0.0], &[1]).unwrap();
    let idx2 = Tensor::from_u32(&ctx, &[0, 1, 0, 1], &[2, 2]).unwrap();

    expect_err(permute(&x, &[0, 1]), &["[2, 3, 4]", "[0, 1]"]);
    expect_err(permute(&x, &[0, 1, 1]), &["[2, 3, 4]", "[0, 1, 1]"]);
    expect_err(permute(&x, &[0, 1, 3]), &["[2, 3, 4]", "[0, 1, 3]"]);
    expect_err(transpose(&x, 0, 3), &["[2, 3, 4]", "axis 3"]);
    expect_err(slice(&x, 3, 0, 1), &["[2, 3, 4]", "axis 3"]);
    expect_err(slice(&x, 1, 2, 4), &["[2, 3, 4]", "2..4"]);
    expect_err(slice(&x, 1, 2, 1), &["[2, 3, 4]", "2..1"]);
    expect_err(repeat(&x, &[2, 2]), &["[2, 3, 4]", "[2, 2]"]);
    expect_err(concat(&[&x, &y], 0), &["[2, 3, 4]", "[2, 5, 4]"]);
    expect_err(concat(&[&x, &z], 0), &["[2, 3, 4]", "[2, 3]"]);
    expect_err(concat(&[&x, &u], 0), &["U32", "F32"]);
    expect_err(concat(&[&x, &y], 3), &["[2, 3, 4]", "axis 3"]);
    expect_err(concat(&[], 0), &["at least one"]);
    expect_err(gather(&x, 3, &idx2), &["[2, 3, 4]", "axis 3"]);
    expect_err(gather(&x, 0, &fidx), &["indices", "U32"]);
    expect_err(index_select(&x, 0, &idx2), &["[2, 2]", "1-D"]);
    expect_err(embedding(&x, &idx2), &["[2, 3, 4]", "[V, D]"]);
    expect_err(
        gather_host(&x, 1, &[0, 3], &[2]),
        &["index 3", "axis 1", "[2, 3, 4]"],
    );
}

/// The `kernel run` entries, driven through the registry as the CLI does.
#[test]
fn cli_ops_run_through_the_registry() {
    use latentact::op_table::find_forward as find;
    use latentact::ops::registry::{Attrs, Inputs};
    use std::collections::BTreeMap;
    let ctx = ctx();
    let shape = [2usize, 3, 4];
    let x = f32_data(&shape, 700);
    let t = Tensor::from_slice(&ctx, &x, &shape).unwrap();
    let run = |name: &str, tensors: Vec<(&str, Tensor)>, attrs: &[(&str, &str)]| {
        let op = find(name).unwrap_or_else(|| panic!("no cli op {name}"));
        let inputs = Inputs {
            ctx: ctx.clone(),
            tensors: tensors
                .into_iter()
                .map(|(k, v)| (k.to_string(), v))
                .collect::<BTreeMap<_, _>>(),
        };
        let mut a = Attrs::default();
        for (k, v) in attrs {
            a.set(k, v);
        }
        (op.run)(&inputs, &a)
    };
    let y = |r: latentact::Result<Vec<(String, Tensor)>>| {
        let mut outs = r.unwrap();
        assert_eq!(outs.len(), 1);
        assert_eq!(outs[0].0, "y");
        outs.remove(0).1
    };
    check_f32(
        "cli permute",
        &y(run("permute", vec![("x", t.clone())], &[("perm", "2,0,1")])),
        reference::permute(&x, &shape, &[2, 0, 1]),
    );
    check_f32(
        "cli transpose",
        &y(run(
            "transpose",
            vec![("x", t.clone())],
            &[("dim0", "0"), ("dim1", "2")],
        )),
        reference::permute(&x, &shape, &[2, 1, 0]),
    );
    check_f32(
        "cli slice",
        &y(run(
            "slice",
            vec![("x", t.clone())],
            &[("axis", "2"), ("start", "1")],
        )),
        reference::slice(&x, &shape, 2, 1, 4),
    );
    check_f32(
        "cli repeat",
        &y(run(
            "repeat",
            vec![("x", t.clone())],
            &[("repeats", "1,2,1,3")],
        )),
        reference::repeat(&x, &shape, &[1, 2, 1, 3]),
    );
    check_f32(
        "cli concat",
        &y(run(
            "concat",
            vec![("x0", t.clone()), ("x1", t.clone()), ("x2", t.clone())],
            &[("axis", "1")],
        )),
        reference::concat(&[(&x[..], &shape[..]); 3], 1),
    );
    let idx = Tensor::from_u32(&ctx, &[3, 0, 3], &[3]).unwrap();
    check_f32(
        "cli gather",
        &y(run(
            "gather",
            vec![("x", t.clone()), ("indices", idx.clone())],
            &[("axis", "2")],
        )),
        reference::gather(&x, &shape, 2, &[3, 0, 3], &[3]),
    );
    let table = Tensor::from_slice(&ctx, &x, &[6, 4]).unwrap();
    check_f32(
        "cli embedding",
        &y(run(
            "embedding",
            vec![("table", table.clone()), ("indices", idx.clone())],
            &[],
        )),
        reference::embedding(&x, 6, 4, &[3, 0, 3], &[3]),
    );
    // Host-side indices are checked rather than clamped.
    expect_err(
        run(
            "gather",
            vec![("x", t.clone()), ("indices", idx.clone())],
            &[("axis", "1")],
        ),
        &["index 3", "axis 1", "[2, 3, 4]"],
    );
    let bad = Tensor::from_u32(&ctx, &[6], &[1]).unwrap();
    expect_err(
        run("embedding", vec![("table", table), ("indices", bad)], &[]),
        &["index 6", "[6, 4]"],
    );
    expect_err(run("permute", vec![("x", t.clone())], &[]), &["perm"]);
    expect_err(run("concat", vec![("y", t.clone())], &[]), &["x0"]);

    // Negative axes count from the end, as in PyTorch: each op gives what
    // its positive twin gives, and an axis past -rank is named.
    let same =
        |name: &str, tensors: Vec<(&str, Tensor)>, neg: &[(&str, &str)], pos: &[(&str, &str)]| {
            let a = y(run(name, tensors.clone(), neg)).to_vec().unwrap();
            let b = y(run(name, tensors, pos)).to_vec().unwrap();
            assert_eq!(a, b, "{name} {neg:?} vs {pos:?}");
        };
    same(
        "permute",
        vec![("x", t.clone())],
        &[("perm", "-1,0,-2")],
        &[("perm", "2,0,1")],
    );
    same(
        "transpose",
        vec![("x", t.clone())],
        &[("dim0", "-3"), ("dim1", "-1")],
        &[("dim0", "0"), ("dim1", "2")],
    );
    same(
        "slice",
        vec![("x", t.clone())],
        &[("axis", "-1"), ("start", "1")],
        &[("axis", "2"), ("start", "1")],
    );
    same(
        "concat",
        vec![("x0", t.clone()), ("x1", t.clone())],
        &[("axis", "-2")],
        &[("axis", "1")],
    );
    same(
        "gather",
        vec![("x", t.clone()), ("indices", idx.clone())],
        &[("axis", "-1")],
        &[("axis", "2")],
    );
    expect_err(
        run("slice", vec![("x", t.clone())], &[("axis", "-4")]),
        &["axis -4", "[2, 3, 4]"],
    );
    expect_err(
        run("permute", vec![("x", t)], &[("perm", "0,1,3")]),
        &["axis 3", "rank 3"],
    );
}

/// x[start:end:step] along every axis, steps 2, 3 and past the end, against
/// the reference (bit-exact), f32 and u32; step 0 is an error.
#[test]
fn slice_with_step_matches_reference() {
    use latentact::ops::shape::slice_step;
    let ctx = ctx();
    for (k, &shape) in SHAPES.iter().enumerate() {
        let x = f32_data(shape, 700 + k as u64);
        let t = Tensor::from_slice(&ctx, &x, shape).unwrap();
        for axis in 0..shape.len() {
            let n = shape[axis];
            for (s, e, step) in [
                (0, n, 2),
                (1, n, 3),
                (0, n, n + 1),
                (n / 2, n, 2),
                (n, n, 2),
            ] {
                let got = slice_step(&t, axis, s, e, step).unwrap();
                check_f32(
                    &format!("slice {shape:?} axis {axis} {s}:{e}:{step}"),
                    &got,
                    reference::slice_step(&x, shape, axis, s, e, step),
                );
            }
        }
    }
    let shape = [3, 7, 5];
    let x = u32_data(&shape, 9);
    let t = Tensor::from_u32(&ctx, &x, &shape).unwrap();
    check_u32(
        "slice u32 1:7:3",
        &slice_step(&t, 1, 1, 7, 3).unwrap(),
        reference::slice_step(&x, &shape, 1, 1, 7, 3),
    );
    expect_err(slice_step(&t, 1, 0, 7, 0), &["step must be positive"]);
}

/// PyTorch's bounds for kernel run: negative start / end count from the
/// end, bounds clamp to the axis, the step must be positive.
#[test]
fn python_slice_bounds_follow_pytorch() {
    use latentact::ops::shape::python_slice_bounds;
    let b = |s, e, st| python_slice_bounds("t", 7, s, e, st);
    assert_eq!(b(0, None, 1).unwrap(), (0, 7, 1));
    assert_eq!(b(-3, None, 2).unwrap(), (4, 7, 2));
    assert_eq!(b(1, Some(-1), 2).unwrap(), (1, 6, 2));
    assert_eq!(b(2, Some(100), 3).unwrap(), (2, 7, 3));
    assert_eq!(b(-100, Some(3), 1).unwrap(), (0, 3, 1));
    assert_eq!(b(5, Some(2), 1).unwrap(), (5, 5, 1)); // empty, as in PyTorch
    let err = b(0, None, 0).unwrap_err().to_string();
    assert!(
        err.contains("step must be positive") && err.contains("step=0"),
        "{err}"
    );
    let err = b(0, None, -1).unwrap_err().to_string();
    assert!(err.contains("step=-1"), "{err}");
}

/// torch.gather along every axis (index shorter than x off the axis, and
/// longer or shorter along it) against the reference, f32 and u32, and its
/// shape errors.
#[test]
fn gather_elements_matches_reference() {
    use latentact::ops::shape::gather_elements;
    let ctx = ctx();
    for (k, &shape) in SHAPES.iter().enumerate() {
        let x = f32_data(shape, 800 + k as u64);
        let t = Tensor::from_slice(&ctx, &x, shape).unwrap();
        for axis in 0..shape.len() {
            // Index shape: one shorter off the axis where possible, 3 along it.
            let ishape: Vec<usize> = (0..shape.len())
                .map(|d| {
                    if d == axis {
                        3
                    } else {
                        shape[d].saturating_sub(1).max(1)
                    }
                })
                .collect();
            let n: usize = ishape.iter().product();
            let idx: Vec<u32> = (0..n as u32)
                .map(|i| i.wrapping_mul(2654435761) % shape[axis] as u32)
                .collect();
            let ti = Tensor::from_u32(&ctx, &idx, &ishape).unwrap();
            let got = gather_elements(&t, axis, &ti).unwrap();
            let want = reference::gather_elements(&x, shape, axis, &idx, &ishape);
            check_f32(
                &format!("gather_elements {shape:?} axis {axis} index {ishape:?}"),
                &got,
                (want, ishape.clone()),
            );
        }
    }
    let shape = [2, 3, 4];
    let x = u32_data(&shape, 5);
    let t = Tensor::from_u32(&ctx, &x, &shape).unwrap();
    let idx = vec![3u32, 0, 1, 2, 2, 1];
    let ti = Tensor::from_u32(&ctx, &idx, &[1, 3, 2]).unwrap();
    check_u32(
        "gather_elements u32 axis 2",
        &gather_elements(&t, 2, &ti).unwrap(),
        (
            reference::gather_elements(&x, &shape, 2, &idx, &[1, 3, 2]),
            vec![1, 3, 2],
        ),
    );
    let bad_rank = Tensor::from_u32(&ctx, &[0, 1], &[2]).unwrap();
    expect_err(gather_elements(&t, 0, &bad_rank), &["rank", "[2, 3, 4]"]);
    let too_long = Tensor::from_u32(&ctx, &[0; 8], &[1, 4, 2]).unwrap();
    expect_err(gather_elements(&t, 2, &too_long), &["longer", "axis 1"]);
}
