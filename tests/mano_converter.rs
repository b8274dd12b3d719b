//! tools/mano_to_safetensors.py end to end: a pickle in the official MANO
//! layout (numpy arrays, a chumpy `Ch` for shapedirs, a scipy csc matrix for
//! J_regressor, kintree_table with 2³²−1 at the root) is built here by a
//! python3 snippet — with stand-in classes registered under chumpy's, scipy's
//! and (without numpy) numpy's own module and class names, so the pickle
//! refers to exactly the globals the real file does — converted, and read
//! back with our loader. The model values are the procedural hand's, so the
//! output must equal it exactly (f32 values survive f64 and back).
//!
//! Needs python3 (the converter itself needs nothing else); the variants
//! built with real numpy run when `import numpy` works and say so otherwise.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use latentact::mano::procedural::right_hand;
use latentact::mano::ManoAsset;

const CONVERTER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tools/mano_to_safetensors.py");

/// Writes the official layout from raw arrays in `dir` (manifest.json +
/// NAME.bin). Modes: standin (protocol 2, bytes payloads), standin-py2
/// (payloads as latin-1 str, as a Python 2 pickle loads), standin-p0 (text
/// protocol 0), numpy (real numpy, protocol 2), numpy-p5 (protocol 5),
/// missing (no posedirs), evil (a global that runs a command), not-a-dict.
const MAKE_PICKLE: &str = r#"
import json, os, pickle, struct, sys, types

mode, data_dir, out = sys.argv[1], sys.argv[2], sys.argv[3]
manifest = json.load(open(os.path.join(data_dir, "manifest.json")))

def module(name):
    m = types.ModuleType(name)
    sys.modules[name] = m
    parent, _, child = name.rpartition(".")
    if parent:
        setattr(sys.modules[parent], child, m)
    return m

# chumpy.ch.Ch: its __getstate__ is its __dict__ less _parents and _cache.
module("chumpy"); chumpy_ch = module("chumpy.ch")
class Ch(object):
    def __init__(self, x):
        self.x = x
        self._dirty_vars = set()
        self._itr = None
        self._depends_on_deps = {}
        self._make_dense = False
        self._make_sparse = False
Ch.__module__ = "chumpy.ch"; chumpy_ch.Ch = Ch

# scipy.sparse.csc.csc_matrix, as in the Python 2 era file; Python 3 era
# pickles (bytes payloads, real numpy) name scipy >= 1.8's scipy.sparse._csc.
sparse_path = "scipy.sparse._csc" if mode in ("standin", "numpy", "numpy-p5") else "scipy.sparse.csc"
module("scipy"); module("scipy.sparse"); scipy_csc = module(sparse_path)
class csc_matrix(object):
    def __init__(self, shape, data, indices, indptr):
        self._shape = shape
        self.maxprint = 50
        self.data, self.indices, self.indptr = data, indices, indptr
csc_matrix.__module__ = sparse_path; scipy_csc.csc_matrix = csc_matrix

CODES = {"f8": "d", "i8": "q", "u4": "I", "i4": "i"}

if mode.startswith("numpy"):
    import numpy as np
    def array(values, shape, code, fortran=False):
        a = np.array(values, dtype="<" + code).reshape(shape)
        return np.asfortranarray(a) if fortran else a
else:
    np_mod = module("numpy"); module("numpy.core"); multiarray = module("numpy.core.multiarray")
    def _reconstruct(*args):
        raise RuntimeError("only for pickling")
    _reconstruct.__module__ = "numpy.core.multiarray"; multiarray._reconstruct = _reconstruct
    class dtype(object):
        def __init__(self, code, align=False, copy=False):
            self.code = code
        def __reduce__(self):
            return (dtype, (self.code, False, True), (3, "<", None, None, None, -1, -1, 0))
    dtype.__module__ = "numpy"; np_mod.dtype = dtype
    class ndarray(object):
        def __init__(self, raw, shape, code, fortran):
            self.raw, self.shape, self.code, self.fortran = raw, shape, code, fortran
        def __reduce__(self):
            raw = self.raw.decode("latin-1") if mode != "standin" else self.raw
            return (_reconstruct, (ndarray, (0,), b"b"),
                    (1, self.shape, dtype(self.code), self.fortran, raw))
    ndarray.__module__ = "numpy"; np_mod.ndarray = ndarray
    def array(values, shape, code, fortran=False):
        if fortran:  # column-major payload, as numpy pickles a Fortran-ordered array
            strides, s = [], 1
            for d in reversed(shape):
                strides.insert(0, s); s *= d
            order = sorted(range(len(values)),
                           key=lambda i: [(i // st) % d for st, d in zip(strides, shape)][::-1])
            values = [values[i] for i in order]
        raw = struct.pack("<%d%s" % (len(values), CODES[code]), *values)
        return ndarray(raw, tuple(shape), code, fortran)

def read(name):
    spec = manifest[name]
    raw = open(os.path.join(data_dir, name + ".bin"), "rb").read()
    n = len(raw) // struct.calcsize("<" + CODES[spec["code"]])
    return list(struct.unpack("<%d%s" % (n, CODES[spec["code"]]), raw)), spec["shape"], spec["code"]

def plain(name, fortran=False):
    values, shape, code = read(name)
    return array(values, shape, code, fortran)

dense, (rows, cols), _ = read("J_regressor")
data, indices, indptr = [], [], [0]
for c in range(cols):
    for r in range(rows):
        if dense[r * cols + c] != 0.0:
            data.append(dense[r * cols + c]); indices.append(r)
    indptr.append(len(data))

model = {
    "v_template": plain("v_template"),
    "shapedirs": Ch(plain("shapedirs")),
    "posedirs": plain("posedirs"),
    "J_regressor": csc_matrix((rows, cols), array(data, [len(data)], "f8"),
                              array(indices, [len(indices)], "i4"),
                              array(indptr, [len(indptr)], "i4")),
    "weights": plain("weights", fortran=True),
    "kintree_table": plain("kintree_table"),
    "f": plain("f"),
    "hands_components": plain("hands_components"),
    "hands_mean": plain("hands_mean"),
    "J": plain("J"),
    "bs_style": "lbs",
    "bs_type": "lrotmin",
}
if mode == "missing":
    del model["posedirs"]
if mode == "evil":
    class Evil(object):
        def __reduce__(self):
            return (os.system, ("echo ran > " + os.path.join(data_dir, "evil-ran"),))
    model["bs_style"] = Evil()
if mode == "not-a-dict":
    model = [1, 2, 3]
protocol = {"standin-p0": 0, "numpy-p5": 5}.get(mode, 2)
with open(out, "wb") as f:
    pickle.dump(model, f, protocol=protocol)
"#;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("latentact-mano-converter-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn python_ok(args: &[&str]) -> bool {
    Command::new("python3")
        .args(args)
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false)
}

/// The procedural hand's arrays in the pickle's dtypes, plus a PCA basis.
fn write_inputs(dir: &Path) -> ManoAsset {
    std::fs::create_dir_all(dir).unwrap();
    let mut asset = right_hand();
    asset.hands_components = Some(
        (0..45 * 45)
            .map(|i| ((i % 97) as f32 - 48.0) / 64.0)
            .collect(),
    );
    asset.hands_mean = Some((0..45).map(|i| (i as f32 - 22.0) / 100.0).collect());
    let a = &asset.arrays;
    let mut manifest = serde_json::Map::new();
    let mut put = |name: &str, shape: &[usize], code: &str, bytes: Vec<u8>| {
        std::fs::write(dir.join(format!("{name}.bin")), bytes).unwrap();
        manifest.insert(
            name.to_string(),
            serde_json::json!({"shape": shape, "code": code}),
        );
    };
    let f64s = |v: &[f32]| {
        v.iter()
            .flat_map(|&x| (x as f64).to_le_bytes())
            .collect::<Vec<u8>>()
    };
    put("v_template", &[778, 3], "f8", f64s(&a.v_template));
    put("shapedirs", &[778, 3, 10], "f8", f64s(&a.shapedirs));
    put("posedirs", &[778, 3, 135], "f8", f64s(&a.posedirs));
    put("J_regressor", &[16, 778], "f8", f64s(&a.j_regressor));
    put("weights", &[778, 16], "f8", f64s(&a.weights));
    put(
        "hands_components",
        &[45, 45],
        "f8",
        f64s(asset.hands_components.as_ref().unwrap()),
    );
    put(
        "hands_mean",
        &[45],
        "f8",
        f64s(asset.hands_mean.as_ref().unwrap()),
    );
    put("J", &[16, 3], "f8", f64s(&[0.01; 48]));
    // MANO's kintree_table: parents in row 0, root as u32 −1, stored as int64.
    let table: Vec<i64> = a
        .parents
        .iter()
        .map(|&p| if p < 0 { u32::MAX as i64 } else { p })
        .chain(0..16)
        .collect();
    put(
        "kintree_table",
        &[2, 16],
        "i8",
        table.iter().flat_map(|v| v.to_le_bytes()).collect(),
    );
    put(
        "f",
        &[1538, 3],
        "u4",
        asset
            .faces
            .iter()
            .flatten()
            .flat_map(|v| v.to_le_bytes())
            .collect(),
    );
    std::fs::write(
        dir.join("manifest.json"),
        serde_json::to_string(&manifest).unwrap(),
    )
    .unwrap();
    asset
}

fn make_pickle(mode: &str, dir: &Path) -> PathBuf {
    let out = dir.join(format!("{mode}.pkl"));
    let o = Command::new("python3")
        .arg("-c")
        .arg(MAKE_PICKLE)
        .arg(mode)
        .arg(dir)
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "making the {mode} pickle: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    out
}

fn convert(pickle: &Path, out: &Path) -> Output {
    Command::new("python3")
        .arg(CONVERTER)
        .arg(pickle)
        .arg(out)
        .output()
        .unwrap()
}

fn check_round_trip(mode: &str, dir: &Path, want: &ManoAsset) {
    let pickle = make_pickle(mode, dir);
    let out = dir.join(format!("{mode}.safetensors"));
    let o = convert(&pickle, &out);
    assert!(
        o.status.success(),
        "{mode}: converter failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let got = ManoAsset::load(&out).unwrap_or_else(|e| panic!("{mode}: {e:#}"));
    assert_eq!(
        got.arrays.parents,
        latentact::ops::lbs::MANO_PARENTS.to_vec()
    );
    assert!(
        got == *want,
        "{mode}: the converted asset differs from the pickled model"
    );
}

#[test]
fn converts_the_official_layout() {
    if !python_ok(&["--version"]) {
        eprintln!("SKIPPED tests/mano_converter.rs: python3 not found (install CPython 3)");
        return;
    }
    let dir = scratch("layout");
    let want = write_inputs(&dir);
    for mode in ["standin", "standin-py2", "standin-p0"] {
        check_round_trip(mode, &dir, &want);
    }
    if python_ok(&["-c", "import numpy"]) {
        for mode in ["numpy", "numpy-p5"] {
            check_round_trip(mode, &dir, &want);
        }
    } else {
        eprintln!(
            "SKIPPED the real-numpy variants of converts_the_official_layout: `import numpy` \
             failed (python3 -m pip install numpy); the stand-in variants ran"
        );
    }
}

#[test]
fn reports_bad_pickles() {
    if !python_ok(&["--version"]) {
        eprintln!("SKIPPED tests/mano_converter.rs: python3 not found (install CPython 3)");
        return;
    }
    let dir = scratch("bad");
    write_inputs(&dir);
    let out = dir.join("bad.safetensors");
    let expect_error = |pickle: &Path, needle: &str| {
        let o = convert(pickle, &out);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success(),
            "{}: expected a failure",
            pickle.display()
        );
        assert!(
            err.contains(needle),
            "{}: {err:?} should mention {needle:?}",
            pickle.display()
        );
        assert!(!out.exists(), "no output on failure");
    };
    expect_error(&make_pickle("missing", &dir), "missing 'posedirs'");
    expect_error(&make_pickle("not-a-dict", &dir), "expected MANO's dict");
    let evil = make_pickle("evil", &dir);
    expect_error(&evil, "refusing to load it");
    assert!(
        !dir.join("evil-ran").exists(),
        "the converter ran code from the pickle"
    );
    // A truncated file.
    let standin = std::fs::read(make_pickle("standin", &dir)).unwrap();
    let truncated = dir.join("truncated.pkl");
    std::fs::write(&truncated, &standin[..standin.len() / 2]).unwrap();
    expect_error(&truncated, "not a readable MANO pickle");
}
