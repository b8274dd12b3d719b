//! Value checks shared by the writer (per clip, before anything is written)
//! and the reader (per shard tensor). Messages name the dataset clip index
//! and the position inside the clip; callers prefix the file and tensor.

use super::{ClipLabels, Taxonomy};

/// Describes element `i` of one clip's data: "frame f, index e" when the
/// data is per frame (`per_frame` elements each), else "index i".
fn position(i: usize, per_frame: Option<usize>) -> String {
    match per_frame {
        Some(w) => format!("frame {}, index {}", i / w, i % w),
        None => format!("index {i}"),
    }
}

/// NaN or ±inf anywhere. `data` holds consecutive clips of `per_clip`
/// values, the first being dataset clip `first_clip`.
pub(crate) fn check_finite(
    data: &[f32],
    per_clip: usize,
    per_frame: Option<usize>,
    first_clip: usize,
) -> Result<(), String> {
    match data.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(format!(
            "clip {}: {} at {}",
            first_clip + i / per_clip,
            data[i],
            position(i % per_clip, per_frame)
        )),
    }
}

/// Only 0 and 1.
pub(crate) fn check_binary(
    data: &[u8],
    per_clip: usize,
    per_frame: Option<usize>,
    first_clip: usize,
) -> Result<(), String> {
    match data.iter().position(|&v| v > 1) {
        None => Ok(()),
        Some(i) => Err(format!(
            "clip {}: value {} at {} (must be 0 or 1)",
            first_clip + i / per_clip,
            data[i],
            position(i % per_clip, per_frame)
        )),
    }
}

/// Ids in range of the taxonomy and each task's (object, action) equal to
/// the clip's object and action. Err is (tensor name, message).
pub(crate) fn check_labels(
    labels: &[ClipLabels],
    taxonomy: &Taxonomy,
    first_clip: usize,
) -> Result<(), (&'static str, String)> {
    for (i, l) in labels.iter().enumerate() {
        let clip = first_clip + i;
        for (tensor, what, id, count) in [
            ("action_id", "action", l.action, taxonomy.actions.len()),
            ("object_id", "object", l.object, taxonomy.objects.len()),
            ("task_id", "task", l.task, taxonomy.tasks.len()),
            ("scene_id", "scene", l.scene, taxonomy.scenes.len()),
        ] {
            if id as usize >= count {
                return Err((
                    tensor,
                    format!("clip {clip}: {what} id {id} is out of range ({count} {what}s)"),
                ));
            }
        }
        let t = taxonomy.tasks[l.task as usize];
        if (t.object, t.action) != (l.object, l.action) {
            return Err((
                "task_id",
                format!(
                    "clip {clip}: task {} ({:?}) is (object {}, action {}), but the clip has \
                     object {} and action {}",
                    l.task,
                    taxonomy.task_name(l.task),
                    t.object,
                    t.action,
                    l.object,
                    l.action
                ),
            ));
        }
    }
    Ok(())
}
