//! HCTFormer against the official `FeedForward` (ap229997/latentact,
//! `models/vq/encdec.py`, commit 28511e2) at the paper preset: the same
//! parameters, name for name and shape for shape.

mod common;

use std::collections::BTreeMap;

use latentact::data::FeatureDims;
use latentact::model::contact_module::GridRange;
use latentact::model::hctformer::HctFormer;
use latentact::model::Preset;

/// The state_dict of the official FeedForward with `opt.code_dim` 512,
/// `video_feats` 768, text 512, `contact_grid` 16, `contact_dim` 16,
/// window 30, `dim_pose` 70, `contact_map` on, written out from its
/// `__init__` (torch.nn defaults: dim_feedforward 2048, norms with bias).
/// Left out: the template layer `dec.*` (TransformerDecoder deep-copies it
/// into `transformer.layers.*`, and forward never calls it) and the
/// contact module, which is compared separately below.
fn official_feedforward() -> BTreeMap<String, Vec<usize>> {
    let (d, ffn, t) = (512, 2048, 30);
    let mut m = BTreeMap::new();
    let mut put = |name: String, shape: &[usize]| {
        m.insert(name, shape.to_vec());
    };
    put("pos_enc".into(), &[t, d]);
    for i in 0..4 {
        let l = format!("transformer.layers.{i}");
        for attn in ["self_attn", "multihead_attn"] {
            put(format!("{l}.{attn}.in_proj_weight"), &[3 * d, d]);
            put(format!("{l}.{attn}.in_proj_bias"), &[3 * d]);
            put(format!("{l}.{attn}.out_proj.weight"), &[d, d]);
            put(format!("{l}.{attn}.out_proj.bias"), &[d]);
        }
        put(format!("{l}.linear1.weight"), &[ffn, d]);
        put(format!("{l}.linear1.bias"), &[ffn]);
        put(format!("{l}.linear2.weight"), &[d, ffn]);
        put(format!("{l}.linear2.bias"), &[d]);
        for n in ["norm1", "norm2", "norm3"] {
            put(format!("{l}.{n}.weight"), &[d]);
            put(format!("{l}.{n}.bias"), &[d]);
        }
    }
    let joint_dim = 768 + 512 + 2 * 16;
    for (name, rows, cols) in [
        ("head.0", 128, d),
        ("head.2", 70, 128),
        ("joint_mlp.0", d, joint_dim),
        ("joint_mlp.2", d, d),
        ("joint_mlp.4", d, d),
        ("contact_map.fc.0", 512, d),
        ("contact_map.fc.2", 512, 512),
        ("contact_map.fc.4", 778, 512),
    ] {
        put(format!("{name}.weight"), &[rows, cols]);
        put(format!("{name}.bias"), &[rows]);
    }
    m
}

fn ours() -> BTreeMap<String, Vec<usize>> {
    let range = GridRange::from_points(&[0.0, 0.0, 0.0, 1.0, 1.0, 1.0], &[true, true]).unwrap();
    let m = HctFormer::new(
        &common::ctx(),
        &Preset::paper(),
        FeatureDims::default(),
        range,
        0,
    )
    .unwrap();
    m.store
        .tensors
        .iter()
        .map(|(k, v)| (k.clone(), v.shape().to_vec()))
        .collect()
}

#[test]
fn hctformer_is_the_official_feedforward_at_the_paper_preset() {
    let ours = ours();
    let official = official_feedforward();
    let model: BTreeMap<_, _> = ours
        .iter()
        // Frozen, data-derived tensors of ours, not learned parameters: the
        // standardisation and the text prior.
        .filter(|(k, _)| {
            !k.starts_with("contact_module.") && !k.starts_with("norm.") && !k.starts_with("prior.")
        })
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    let missing: Vec<_> = official
        .keys()
        .filter(|k| !model.contains_key(*k))
        .collect();
    let extra: Vec<_> = model
        .keys()
        .filter(|k| !official.contains_key(*k))
        .collect();
    assert!(
        missing.is_empty(),
        "missing official parameters: {missing:?}"
    );
    assert!(
        extra.is_empty(),
        "parameters the official model lacks: {extra:?}"
    );
    for (name, shape) in &official {
        assert_eq!(&model[name], shape, "{name}");
    }
    let count: usize = official.values().map(|s| s.iter().product::<usize>()).sum();
    let ours_count: usize = model.values().map(|s| s.iter().product::<usize>()).sum();
    assert_eq!(ours_count, count);
    // By hand from torch's modules: 4 decoder layers of 4,204,032, pos_enc
    // 15,360, head 74,694, joint_mlp 1,197,568, ContactMap 924,426.
    assert_eq!(count, 19_028_176);
}

/// The contact module: the official `contact_conv` (heatmap) and
/// `grid_conv` branches are our `heatmap_branch` and `grid_branch`, conv for
/// conv (Sequential indices 0, 3, 6, 9, 12). OUR CHOICE, documented in
/// docs/rvq.md: a learned 32-feature `unknown` replaces the official
/// learned input volumes `unknown_contact` [16³] and `unknown_grid` [3, 16³].
#[test]
fn hctformer_contact_module_matches_the_official_convs() {
    let ours = ours();
    let chans = [(1, "heatmap_branch"), (3, "grid_branch")];
    for (cin, branch) in chans {
        let widths = [cin, 4, 8, 8, 16, 16];
        for i in 0..5 {
            let name = format!("contact_module.{branch}.{}", 3 * i);
            assert_eq!(
                ours[&format!("{name}.weight")],
                vec![widths[i + 1], widths[i], 3, 3, 3],
                "{name}"
            );
            assert_eq!(ours[&format!("{name}.bias")], vec![widths[i + 1]], "{name}");
        }
    }
    // No raw contact point and no goal slot: joint_mlp's input is exactly
    // video + text + the 32 contact-module features.
    assert_eq!(ours["joint_mlp.0.weight"], vec![512, 768 + 512 + 32]);
    assert!(!ours.contains_key("goal_unknown"));
}
