//! The four generalisation splits of the paper (§4.1): task-, object-,
//! action- and scene-level, train:val:test ≈ 80:10:10, disjoint by the
//! held-out attribute (for the object split no object category appears in
//! two of train / val / test, and so on).
//!
//! Construction (`make_splits`, deterministic in the labels and the seed):
//! the clips are grouped by the attribute, the groups shuffled, and whole
//! groups dealt to test, then val, then train, a group going to test while
//! the midpoint of its clips stays below 10% of all clips, and to val below
//! 20%. Because whole groups move, the clip ratios are only approximately
//! 80:10:10 (with 24 actions, one action is ~4% of the clips). Test and val
//! always get at least one group and train at least one.
//!
//! An attribute with exactly two values (the synthetic world's two scenes;
//! the paper's two recording locations) cannot be split three ways: one
//! value is held out and its clips are divided half / half between val and
//! test, which then share that value (`val_test_share_values`); train is
//! still disjoint from both. An attribute with a single value has no split.

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};

use super::shuffle::{shuffle, SplitMix64};
use super::ClipLabels;

/// Fraction of clips aimed at for test and for val.
pub const HELD_OUT_FRACTION: f64 = 0.1;

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SplitKind {
    Task,
    Object,
    Action,
    Scene,
}

impl SplitKind {
    pub const ALL: [SplitKind; 4] = [
        SplitKind::Task,
        SplitKind::Object,
        SplitKind::Action,
        SplitKind::Scene,
    ];

    pub fn name(self) -> &'static str {
        match self {
            SplitKind::Task => "task",
            SplitKind::Object => "object",
            SplitKind::Action => "action",
            SplitKind::Scene => "scene",
        }
    }

    pub fn parse(s: &str) -> Option<SplitKind> {
        SplitKind::ALL.into_iter().find(|k| k.name() == s)
    }

    /// The label this split holds out.
    pub fn attribute(self, l: &ClipLabels) -> u32 {
        match self {
            SplitKind::Task => l.task,
            SplitKind::Object => l.object,
            SplitKind::Action => l.action,
            SplitKind::Scene => l.scene,
        }
    }
}

/// Clip indices (ascending) of each part, and the attribute values held out.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Split {
    pub train: Vec<u32>,
    pub val: Vec<u32>,
    pub test: Vec<u32>,
    /// Attribute values of the val clips (ascending).
    pub val_values: Vec<u32>,
    /// Attribute values of the test clips (ascending).
    pub test_values: Vec<u32>,
    /// Val and test share their held-out values (two-valued attributes).
    #[serde(default)]
    pub val_test_share_values: bool,
}

impl Split {
    pub fn parts(&self) -> [(&'static str, &[u32]); 3] {
        [
            ("train", &self.train),
            ("val", &self.val),
            ("test", &self.test),
        ]
    }
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Splits {
    /// The seed `make_splits` used (informational for hand-made splits).
    pub seed: u64,
    pub kinds: BTreeMap<SplitKind, Split>,
}

impl Splits {
    pub fn get(&self, kind: SplitKind) -> anyhow::Result<&Split> {
        self.kinds.get(&kind).ok_or_else(|| {
            anyhow::anyhow!(
                "this dataset has no {} split (an attribute needs at least two values to hold \
                 one out; present: {:?})",
                kind.name(),
                self.kinds.keys().map(|k| k.name()).collect::<Vec<_>>()
            )
        })
    }

    /// Every index below `num_clips`, each part ascending without repeats,
    /// and no clip in two parts.
    pub(crate) fn validate_indices(&self, num_clips: usize) -> Result<(), String> {
        for (kind, split) in &self.kinds {
            let mut owner: BTreeMap<u32, &str> = BTreeMap::new();
            for (part, clips) in split.parts() {
                if let Some(w) = clips.windows(2).find(|w| w[0] >= w[1]) {
                    return Err(format!(
                        "split {:?} {part}: clip indices must be ascending without repeats \
                         (found {} then {})",
                        kind.name(),
                        w[0],
                        w[1]
                    ));
                }
                for &c in clips {
                    if c as usize >= num_clips {
                        return Err(format!(
                            "split {:?} {part}: clip {c} is out of range ({num_clips} clips)",
                            kind.name()
                        ));
                    }
                    if let Some(other) = owner.insert(c, part) {
                        return Err(format!(
                            "split {:?}: clip {c} is in both {other} and {part}",
                            kind.name()
                        ));
                    }
                }
            }
        }
        Ok(())
    }

    /// The held-out attribute is disjoint between the parts (train against
    /// val and test; val against test unless they share values), and
    /// `val_values` / `test_values` are the values of those clips.
    pub fn validate_against(
        &self,
        labels: &[ClipLabels],
        taxonomy: &super::Taxonomy,
    ) -> Result<(), String> {
        self.validate_indices(labels.len())?;
        for (&kind, split) in &self.kinds {
            // value -> (part, first clip) of the first part that uses it.
            let mut seen: BTreeMap<u32, (&str, u32)> = BTreeMap::new();
            for (part, clips) in split.parts() {
                let mut here = BTreeSet::new();
                for &c in clips {
                    let v = kind.attribute(&labels[c as usize]);
                    here.insert(v);
                    match seen.get(&v) {
                        Some(&(other, first)) if other != part => {
                            let shared_ok =
                                split.val_test_share_values && other == "val" && part == "test";
                            if !shared_ok {
                                return Err(format!(
                                    "split {:?}: {} {v} ({}) is in {other} (clip {first}) and in \
                                     {part} (clip {c})",
                                    kind.name(),
                                    kind.name(),
                                    value_name(taxonomy, kind, v)
                                ));
                            }
                        }
                        Some(_) => {}
                        None => {
                            seen.insert(v, (part, c));
                        }
                    }
                }
                let listed = match part {
                    "val" => Some(&split.val_values),
                    "test" => Some(&split.test_values),
                    _ => None,
                };
                if let Some(listed) = listed {
                    let here: Vec<u32> = here.into_iter().collect();
                    if *listed != here {
                        return Err(format!(
                            "split {:?}: {part}_values {listed:?} differ from the {} values of \
                             its clips {here:?}",
                            kind.name(),
                            kind.name()
                        ));
                    }
                }
            }
        }
        Ok(())
    }
}

fn value_name(t: &super::Taxonomy, kind: SplitKind, v: u32) -> String {
    let name = |names: &[String]| names.get(v as usize).cloned().unwrap_or_default();
    match kind {
        SplitKind::Task => t.task_name(v),
        SplitKind::Object => name(&t.objects),
        SplitKind::Action => name(&t.actions),
        SplitKind::Scene => name(&t.scenes),
    }
}

/// The four splits of `labels` (clip i has `labels[i]`); see the module docs.
pub fn make_splits(labels: &[ClipLabels], seed: u64) -> Splits {
    let mut kinds = BTreeMap::new();
    let mut seeds = SplitMix64::new(seed);
    for kind in SplitKind::ALL {
        // One stream per kind, drawn in a fixed order.
        let kind_seed = seeds.next_u64();
        if let Some(split) = split_by(labels, kind, kind_seed) {
            kinds.insert(kind, split);
        }
    }
    Splits { seed, kinds }
}

fn split_by(labels: &[ClipLabels], kind: SplitKind, seed: u64) -> Option<Split> {
    let mut groups: BTreeMap<u32, Vec<u32>> = BTreeMap::new();
    for (i, l) in labels.iter().enumerate() {
        groups.entry(kind.attribute(l)).or_default().push(i as u32);
    }
    if groups.len() < 2 {
        return None;
    }
    let mut values: Vec<u32> = groups.keys().copied().collect();
    shuffle(&mut values, seed);
    let mut split = Split::default();
    if values.len() == 2 {
        let mut held = groups[&values[0]].clone();
        shuffle(&mut held, seed ^ 0x5eed);
        let half = held.len() / 2;
        split.val = held[..half].to_vec();
        split.test = held[half..].to_vec();
        split.train = groups[&values[1]].clone();
        split.val_values = if half > 0 { vec![values[0]] } else { vec![] };
        split.test_values = vec![values[0]];
        split.val_test_share_values = true;
    } else {
        let total = labels.len() as f64;
        let size = |v: u32| groups[&v].len() as f64;
        let (mut test, mut val, mut train) = (Vec::new(), Vec::new(), Vec::new());
        let mut done = 0.0;
        let mut i = 0;
        // At least one group each; keep two groups back for val and train.
        test.push(values[0]);
        done += size(values[0]);
        i += 1;
        while i < values.len() - 2 && done + size(values[i]) / 2.0 < HELD_OUT_FRACTION * total {
            test.push(values[i]);
            done += size(values[i]);
            i += 1;
        }
        val.push(values[i]);
        done += size(values[i]);
        i += 1;
        while i < values.len() - 1 && done + size(values[i]) / 2.0 < 2.0 * HELD_OUT_FRACTION * total
        {
            val.push(values[i]);
            done += size(values[i]);
            i += 1;
        }
        train.extend_from_slice(&values[i..]);
        let clips_of = |vs: &[u32]| {
            let mut c: Vec<u32> = vs.iter().flat_map(|v| groups[v].iter().copied()).collect();
            c.sort_unstable();
            c
        };
        split.train = clips_of(&train);
        split.val = clips_of(&val);
        split.test = clips_of(&test);
        val.sort_unstable();
        test.sort_unstable();
        split.val_values = val;
        split.test_values = test;
    }
    split.train.sort_unstable();
    split.val.sort_unstable();
    split.test.sort_unstable();
    Some(split)
}
