//! The synthetic world's taxonomy: 24 manipulation actions (each with a
//! grasp type, a finger-closure profile and a motion primitive), 120 object
//! categories (a primitive shape with a size range, a colour and an
//! affordance class) and the valid (object, action) tasks.
//!
//! Tasks: every object allows the first three ("core") actions of its
//! affordance class, and each further action of the class when an FNV-1a
//! hash of (object name, action name) falls under `EXTRA_KEEP` — so objects
//! of one class differ in their affordances (a jam jar is not a pickle jar),
//! the list is fixed by the names alone, and it comes to about 800 tasks.

use crate::data::{Task, Taxonomy};
use crate::render::Primitive;

/// How the hand holds the object. Fixes the anchor point of the hand on the
/// object (palm or fingertips), the side it approaches from and the finger
/// pose that closure blends towards.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Grasp {
    /// Whole hand around the object from the side (fingers → FIST).
    Power,
    /// Thumb and fingertips from above (fingers → PINCH, wide aperture).
    Precision,
    /// Thumb and index tip from above (fingers → PINCH).
    Pinch,
    /// Open palm on top (fingers stay nearly flat).
    Flat,
    /// Curled fingers behind a side or handle (fingers → FIST, palm off the surface).
    Hook,
    /// Extended index fingertip on top (fingers → POINT).
    Poke,
}

impl Grasp {
    pub const ALL: [Grasp; 6] = [
        Grasp::Power,
        Grasp::Precision,
        Grasp::Pinch,
        Grasp::Flat,
        Grasp::Hook,
        Grasp::Poke,
    ];

    /// Grasps that approach from the side (the others come from above).
    pub fn from_side(self) -> bool {
        matches!(self, Grasp::Power | Grasp::Hook)
    }

    pub fn index(self) -> usize {
        Grasp::ALL.iter().position(|&g| g == self).unwrap()
    }
}

/// The manipulation motion of an action (see `motion.rs` for the curves).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Motion {
    /// Translate the hand by `(right, forward, up)` metres (world axes,
    /// "right"/"forward" as the camera sees the table), smoothly.
    Translate([f32; 3]),
    /// Up by `lift`, then tilt by `degrees` about the horizontal axis
    /// through the grasp point along the camera's right (pouring, flipping).
    LiftTilt { lift: f32, degrees: f32 },
    /// Turn by `degrees` about the object's vertical axis, with a vertical
    /// travel of `rise` metres (screwing moves a cap down, unscrewing up).
    Turn { degrees: f32, rise: f32 },
    /// Oscillate along `(right, forward, up)` `cycles` times, after lifting by `lift`.
    Oscillate {
        amplitude: [f32; 3],
        cycles: f32,
        lift: f32,
    },
    /// Along an arc: up by `height` while moving by `(right, forward)`, then back down.
    Arc { shift: [f32; 2], height: f32 },
    /// Almost still (holding, squeezing): a drift of a few millimetres.
    Still,
}

/// One action verb.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActionSpec {
    pub name: &'static str,
    pub grasp: Grasp,
    /// Finger closure (0 flat … 1 the grasp's target pose) at the start,
    /// at the peak and at the end of the manipulation.
    pub closure: [f32; 3],
    pub motion: Motion,
    /// Whether the object moves rigidly with the hand while grasped.
    pub carries_object: bool,
    /// Fraction of the clip after which the hand lets go and withdraws
    /// (1 = holds to the end).
    pub release_at: f32,
}

const fn act(
    name: &'static str,
    grasp: Grasp,
    closure: [f32; 3],
    motion: Motion,
    carries_object: bool,
    release_at: f32,
) -> ActionSpec {
    ActionSpec {
        name,
        grasp,
        closure,
        motion,
        carries_object,
        release_at,
    }
}

use Grasp::*;
use Motion::*;

/// The 24 actions, in id order.
pub const ACTIONS: [ActionSpec; 24] = [
    act(
        "grab",
        Power,
        [0.35, 0.9, 0.9],
        Translate([0.0, -0.02, 0.06]),
        true,
        1.0,
    ),
    act(
        "open",
        Precision,
        [0.6, 0.8, 0.8],
        LiftTilt {
            lift: 0.05,
            degrees: -35.0,
        },
        false,
        1.0,
    ),
    act(
        "close",
        Flat,
        [0.15, 0.2, 0.2],
        Translate([0.0, 0.03, -0.025]),
        false,
        0.8,
    ),
    act(
        "screw",
        Pinch,
        [0.7, 0.85, 0.8],
        Turn {
            degrees: -150.0,
            rise: -0.008,
        },
        false,
        1.0,
    ),
    act(
        "unscrew",
        Pinch,
        [0.7, 0.85, 0.8],
        Turn {
            degrees: 150.0,
            rise: 0.012,
        },
        false,
        1.0,
    ),
    act(
        "twist",
        Power,
        [0.7, 0.95, 0.9],
        Turn {
            degrees: 70.0,
            rise: 0.0,
        },
        true,
        1.0,
    ),
    act(
        "press",
        Poke,
        [0.8, 0.9, 0.8],
        Oscillate {
            amplitude: [0.0, 0.0, -0.012],
            cycles: 0.5,
            lift: 0.0,
        },
        false,
        0.75,
    ),
    act(
        "push",
        Flat,
        [0.1, 0.15, 0.15],
        Translate([0.0, 0.12, 0.0]),
        true,
        0.85,
    ),
    act(
        "pull",
        Hook,
        [0.6, 0.8, 0.8],
        Translate([0.0, -0.11, 0.0]),
        true,
        1.0,
    ),
    act(
        "slide",
        Flat,
        [0.1, 0.2, 0.2],
        Translate([-0.14, 0.0, 0.0]),
        true,
        0.85,
    ),
    act(
        "rotate",
        Power,
        [0.6, 0.85, 0.85],
        Turn {
            degrees: 90.0,
            rise: 0.0,
        },
        true,
        1.0,
    ),
    act(
        "pour",
        Power,
        [0.7, 0.95, 0.95],
        LiftTilt {
            lift: 0.09,
            degrees: 100.0,
        },
        true,
        1.0,
    ),
    act(
        "insert",
        Precision,
        [0.7, 0.85, 0.85],
        Arc {
            shift: [-0.06, 0.08],
            height: 0.07,
        },
        true,
        0.8,
    ),
    act(
        "remove",
        Precision,
        [0.7, 0.9, 0.9],
        Translate([0.02, -0.06, 0.12]),
        true,
        1.0,
    ),
    act(
        "lift",
        Power,
        [0.7, 0.9, 0.9],
        Translate([0.0, 0.0, 0.15]),
        true,
        1.0,
    ),
    act(
        "place",
        Power,
        [0.85, 0.85, 0.5],
        Arc {
            shift: [-0.12, 0.04],
            height: 0.06,
        },
        true,
        0.8,
    ),
    act(
        "shake",
        Power,
        [0.8, 0.95, 0.95],
        Oscillate {
            amplitude: [0.04, 0.0, 0.02],
            cycles: 3.0,
            lift: 0.07,
        },
        true,
        1.0,
    ),
    act(
        "wipe",
        Flat,
        [0.05, 0.1, 0.1],
        Oscillate {
            amplitude: [0.06, 0.015, 0.0],
            cycles: 2.0,
            lift: 0.0,
        },
        false,
        1.0,
    ),
    act(
        "flip",
        Power,
        [0.75, 0.9, 0.9],
        LiftTilt {
            lift: 0.08,
            degrees: -170.0,
        },
        true,
        1.0,
    ),
    act("squeeze", Power, [0.5, 1.0, 0.6], Still, false, 1.0),
    act(
        "turn",
        Precision,
        [0.65, 0.8, 0.8],
        Turn {
            degrees: -80.0,
            rise: 0.0,
        },
        false,
        1.0,
    ),
    act(
        "tap",
        Poke,
        [0.85, 0.9, 0.85],
        Oscillate {
            amplitude: [0.0, 0.0, 0.02],
            cycles: 2.0,
            lift: 0.0,
        },
        false,
        1.0,
    ),
    act("hold", Power, [0.8, 0.85, 0.85], Still, true, 1.0),
    act(
        "drag",
        Hook,
        [0.55, 0.75, 0.75],
        Translate([0.1, -0.08, 0.0]),
        true,
        1.0,
    ),
];

/// Which actions an object category allows; the first three always.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Affordance {
    Bottle,
    Jar,
    Cup,
    Container,
    FlatItem,
    Device,
    Knob,
    Tool,
    Ball,
    Ring,
    Surface,
    SmallPart,
}

impl Affordance {
    pub fn actions(self) -> &'static [&'static str] {
        match self {
            Affordance::Bottle => &[
                "grab", "pour", "unscrew", "open", "close", "screw", "twist", "lift", "place",
                "shake", "hold", "squeeze",
            ],
            Affordance::Jar => &[
                "unscrew", "screw", "grab", "open", "close", "twist", "lift", "place", "hold",
                "rotate",
            ],
            Affordance::Cup => &[
                "grab", "pour", "lift", "place", "hold", "rotate", "slide", "shake", "push",
            ],
            Affordance::Container => &[
                "open", "close", "pull", "push", "slide", "lift", "place", "flip", "drag", "hold",
                "shake",
            ],
            Affordance::FlatItem => &[
                "grab", "flip", "slide", "push", "lift", "place", "press", "tap", "hold", "drag",
            ],
            Affordance::Device => &[
                "press", "tap", "push", "slide", "hold", "rotate", "turn", "grab", "lift",
            ],
            Affordance::Knob => &["turn", "rotate", "twist", "press", "pull", "push", "tap"],
            Affordance::Tool => &[
                "grab", "lift", "hold", "place", "rotate", "shake", "drag", "insert", "remove",
                "squeeze",
            ],
            Affordance::Ball => &[
                "grab", "squeeze", "lift", "place", "rotate", "hold", "push", "shake",
            ],
            Affordance::Ring => &[
                "grab", "pull", "lift", "hold", "turn", "rotate", "drag", "place",
            ],
            Affordance::Surface => &[
                "wipe", "slide", "push", "pull", "press", "tap", "lift", "flip", "drag",
            ],
            Affordance::SmallPart => &[
                "insert", "remove", "grab", "screw", "unscrew", "twist", "place", "lift", "press",
            ],
        }
    }
}

/// A nominal shape; each clip scales it by a factor from `SIZE_RANGE`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// Upright cylinder (radius, height).
    Cyl(f32, f32),
    /// Box (x, y, z extents; z up).
    Cube(f32, f32, f32),
    /// Sphere (radius).
    Ball(f32),
    /// Capsule lying on the table (radius, cylinder length).
    Rod(f32, f32),
    /// Torus lying flat (major, minor radius).
    Ring(f32, f32),
}

impl Shape {
    /// The render primitive at scale `s`.
    pub fn primitive(self, s: f32) -> Primitive {
        match self {
            Shape::Cyl(r, h) => Primitive::Cylinder {
                radius: r * s,
                height: h * s,
            },
            Shape::Cube(x, y, z) => Primitive::Box {
                size: [x * s, y * s, z * s],
            },
            Shape::Ball(r) => Primitive::Sphere { radius: r * s },
            Shape::Rod(r, l) => Primitive::Capsule {
                radius: r * s,
                length: l * s,
            },
            Shape::Ring(a, b) => Primitive::Torus {
                major_radius: a * s,
                minor_radius: b * s,
            },
        }
    }
}

/// Per-clip scale factor of an object's nominal size.
pub const SIZE_RANGE: (f32, f32) = (0.85, 1.15);

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObjectSpec {
    pub name: &'static str,
    pub affordance: Affordance,
    pub shape: Shape,
}

const fn obj(name: &'static str, affordance: Affordance, shape: Shape) -> ObjectSpec {
    ObjectSpec {
        name,
        affordance,
        shape,
    }
}

use Affordance as A;
use Shape::*;

/// The 120 object categories, in id order.
pub const OBJECTS: [ObjectSpec; 120] = [
    // Bottles (10)
    obj("water bottle", A::Bottle, Cyl(0.035, 0.22)),
    obj("wine bottle", A::Bottle, Cyl(0.037, 0.30)),
    obj("soda bottle", A::Bottle, Cyl(0.032, 0.20)),
    obj("ketchup bottle", A::Bottle, Cyl(0.030, 0.18)),
    obj("shampoo bottle", A::Bottle, Cyl(0.030, 0.19)),
    obj("soap dispenser", A::Bottle, Cyl(0.035, 0.16)),
    obj("spray bottle", A::Bottle, Cyl(0.035, 0.22)),
    obj("oil bottle", A::Bottle, Cyl(0.030, 0.25)),
    obj("milk jug", A::Bottle, Cyl(0.055, 0.24)),
    obj("thermos", A::Bottle, Cyl(0.038, 0.26)),
    // Jars (9)
    obj("jam jar", A::Jar, Cyl(0.040, 0.09)),
    obj("peanut butter jar", A::Jar, Cyl(0.045, 0.11)),
    obj("pickle jar", A::Jar, Cyl(0.050, 0.14)),
    obj("spice jar", A::Jar, Cyl(0.020, 0.08)),
    obj("cookie jar", A::Jar, Cyl(0.070, 0.18)),
    obj("coffee can", A::Jar, Cyl(0.050, 0.13)),
    obj("paint can", A::Jar, Cyl(0.060, 0.12)),
    obj("pill bottle", A::Jar, Cyl(0.020, 0.07)),
    obj("honey jar", A::Jar, Cyl(0.035, 0.10)),
    // Cups and vessels (10)
    obj("mug", A::Cup, Cyl(0.040, 0.10)),
    obj("teacup", A::Cup, Cyl(0.038, 0.07)),
    obj("drinking glass", A::Cup, Cyl(0.035, 0.12)),
    obj("measuring cup", A::Cup, Cyl(0.045, 0.09)),
    obj("bowl", A::Cup, Cyl(0.070, 0.06)),
    obj("pitcher", A::Cup, Cyl(0.060, 0.20)),
    obj("teapot", A::Cup, Cyl(0.065, 0.14)),
    obj("kettle", A::Cup, Cyl(0.070, 0.20)),
    obj("vase", A::Cup, Cyl(0.045, 0.22)),
    obj("flower pot", A::Cup, Cyl(0.060, 0.12)),
    // Box containers (11)
    obj("shoebox", A::Container, Cube(0.30, 0.18, 0.11)),
    obj("cereal box", A::Container, Cube(0.19, 0.07, 0.28)),
    obj("tissue box", A::Container, Cube(0.22, 0.12, 0.09)),
    obj("jewelry box", A::Container, Cube(0.10, 0.08, 0.05)),
    obj("lunch box", A::Container, Cube(0.20, 0.14, 0.07)),
    obj("toolbox", A::Container, Cube(0.35, 0.17, 0.15)),
    obj("storage bin", A::Container, Cube(0.30, 0.20, 0.15)),
    obj("pencil case", A::Container, Cube(0.20, 0.06, 0.04)),
    obj("first aid kit", A::Container, Cube(0.22, 0.15, 0.07)),
    obj("egg carton", A::Container, Cube(0.30, 0.10, 0.07)),
    obj("milk carton", A::Container, Cube(0.07, 0.07, 0.19)),
    // Flat items (10)
    obj("book", A::FlatItem, Cube(0.15, 0.22, 0.030)),
    obj("phone", A::FlatItem, Cube(0.07, 0.15, 0.009)),
    obj("tablet", A::FlatItem, Cube(0.17, 0.24, 0.008)),
    obj("notebook", A::FlatItem, Cube(0.15, 0.21, 0.012)),
    obj("magazine", A::FlatItem, Cube(0.21, 0.28, 0.006)),
    obj("wallet", A::FlatItem, Cube(0.11, 0.09, 0.015)),
    obj("remote control", A::FlatItem, Cube(0.05, 0.18, 0.020)),
    obj("photo frame", A::FlatItem, Cube(0.13, 0.18, 0.015)),
    obj("clipboard", A::FlatItem, Cube(0.23, 0.32, 0.010)),
    obj("plate", A::FlatItem, Cyl(0.12, 0.015)),
    // Devices (10)
    obj("calculator", A::Device, Cube(0.08, 0.15, 0.015)),
    obj("stapler", A::Device, Cube(0.04, 0.15, 0.05)),
    obj("alarm clock", A::Device, Cube(0.10, 0.06, 0.08)),
    obj("speaker", A::Device, Cube(0.08, 0.08, 0.15)),
    obj("game controller", A::Device, Cube(0.15, 0.10, 0.05)),
    obj("keypad", A::Device, Cube(0.08, 0.10, 0.02)),
    obj("power strip", A::Device, Cube(0.06, 0.30, 0.04)),
    obj("toaster", A::Device, Cube(0.28, 0.17, 0.19)),
    obj("computer mouse", A::Device, Cube(0.06, 0.11, 0.035)),
    obj("coffee machine", A::Device, Cube(0.20, 0.25, 0.30)),
    // Knobs and dials (10)
    obj("stove knob", A::Knob, Cyl(0.022, 0.025)),
    obj("volume dial", A::Knob, Cyl(0.018, 0.020)),
    obj("faucet handle", A::Knob, Cyl(0.020, 0.050)),
    obj("door knob", A::Knob, Cyl(0.028, 0.060)),
    obj("thermostat", A::Knob, Cyl(0.040, 0.030)),
    obj("radio dial", A::Knob, Cyl(0.025, 0.020)),
    obj("kitchen timer", A::Knob, Cyl(0.035, 0.040)),
    obj("lamp switch", A::Knob, Cyl(0.012, 0.020)),
    obj("drawer knob", A::Knob, Cyl(0.015, 0.025)),
    obj("combination lock", A::Knob, Cyl(0.025, 0.015)),
    // Tools and utensils (12)
    obj("hammer", A::Tool, Rod(0.015, 0.25)),
    obj("screwdriver", A::Tool, Rod(0.012, 0.18)),
    obj("wrench", A::Tool, Rod(0.010, 0.20)),
    obj("knife", A::Tool, Rod(0.010, 0.22)),
    obj("spoon", A::Tool, Rod(0.008, 0.16)),
    obj("fork", A::Tool, Rod(0.008, 0.17)),
    obj("spatula", A::Tool, Rod(0.012, 0.28)),
    obj("toothbrush", A::Tool, Rod(0.007, 0.17)),
    obj("pen", A::Tool, Rod(0.005, 0.14)),
    obj("marker", A::Tool, Rod(0.009, 0.13)),
    obj("flashlight", A::Tool, Rod(0.020, 0.16)),
    obj("rolling pin", A::Tool, Rod(0.025, 0.30)),
    // Balls and round things (10)
    obj("tennis ball", A::Ball, Ball(0.033)),
    obj("baseball", A::Ball, Ball(0.037)),
    obj("orange", A::Ball, Ball(0.038)),
    obj("apple", A::Ball, Ball(0.040)),
    obj("lemon", A::Ball, Ball(0.030)),
    obj("stress ball", A::Ball, Ball(0.030)),
    obj("melon", A::Ball, Ball(0.080)),
    obj("onion", A::Ball, Ball(0.035)),
    obj("ornament", A::Ball, Ball(0.030)),
    obj("light bulb", A::Ball, Ball(0.030)),
    // Rings and handles (8)
    obj("ring handle", A::Ring, Ring(0.030, 0.008)),
    obj("tape roll", A::Ring, Ring(0.040, 0.020)),
    obj("bracelet", A::Ring, Ring(0.035, 0.006)),
    obj("donut", A::Ring, Ring(0.040, 0.018)),
    obj("key ring", A::Ring, Ring(0.020, 0.004)),
    obj("hoop", A::Ring, Ring(0.080, 0.006)),
    obj("drawer pull", A::Ring, Ring(0.025, 0.006)),
    obj("headphones", A::Ring, Ring(0.080, 0.012)),
    // Surfaces (9)
    obj("cutting board", A::Surface, Cube(0.35, 0.25, 0.020)),
    obj("tray", A::Surface, Cube(0.40, 0.28, 0.020)),
    obj("laptop", A::Surface, Cube(0.33, 0.23, 0.020)),
    obj("table mat", A::Surface, Cube(0.40, 0.30, 0.004)),
    obj("baking sheet", A::Surface, Cube(0.40, 0.28, 0.015)),
    obj("whiteboard", A::Surface, Cube(0.45, 0.30, 0.015)),
    obj("mirror", A::Surface, Cube(0.30, 0.40, 0.010)),
    obj("towel", A::Surface, Cube(0.30, 0.30, 0.010)),
    obj("sponge", A::Surface, Cube(0.10, 0.07, 0.030)),
    // Small parts (11)
    obj("battery", A::SmallPart, Rod(0.007, 0.036)),
    obj("plug", A::SmallPart, Cube(0.035, 0.040, 0.025)),
    obj("bottle cap", A::SmallPart, Cyl(0.015, 0.012)),
    obj("cork", A::SmallPart, Cyl(0.012, 0.040)),
    obj("usb stick", A::SmallPart, Cube(0.020, 0.050, 0.008)),
    obj("key", A::SmallPart, Cube(0.025, 0.060, 0.004)),
    obj("jar lid", A::SmallPart, Cyl(0.045, 0.012)),
    obj("coin", A::SmallPart, Cyl(0.012, 0.003)),
    obj("chess piece", A::SmallPart, Cyl(0.013, 0.045)),
    obj("dice", A::SmallPart, Cube(0.016, 0.016, 0.016)),
    obj("lipstick", A::SmallPart, Cyl(0.010, 0.075)),
];

/// The two scenes, in id order.
pub const SCENES: [&str; 2] = ["kitchen counter", "workshop bench"];

/// Share of an affordance class's non-core actions an object keeps.
const EXTRA_KEEP: f64 = 0.58;

/// The action id called `name`.
pub fn action_id(name: &str) -> Option<u32> {
    ACTIONS
        .iter()
        .position(|a| a.name == name)
        .map(|i| i as u32)
}

fn keeps_extra(object: &str, action: &str) -> bool {
    let key = format!("{object}/{action}");
    let h = crate::data::fnv1a64(key.as_bytes());
    // Top 53 bits as a uniform in [0, 1).
    ((h >> 11) as f64 / (1u64 << 53) as f64) < EXTRA_KEEP
}

/// The valid tasks, object-major, actions in id order within an object.
pub fn tasks() -> Vec<Task> {
    let mut out = Vec::new();
    for (o, spec) in OBJECTS.iter().enumerate() {
        let allowed = spec.affordance.actions();
        let mut ids: Vec<u32> = allowed
            .iter()
            .enumerate()
            .filter(|(k, a)| *k < 3 || keeps_extra(spec.name, a))
            .map(|(_, a)| action_id(a).expect("affordance lists name known actions"))
            .collect();
        ids.sort_unstable();
        out.extend(ids.into_iter().map(|action| Task {
            object: o as u32,
            action,
        }));
    }
    out
}

/// The manifest taxonomy of the synthetic world.
pub fn taxonomy() -> Taxonomy {
    Taxonomy {
        actions: ACTIONS.iter().map(|a| a.name.to_string()).collect(),
        objects: OBJECTS.iter().map(|o| o.name.to_string()).collect(),
        tasks: tasks(),
        scenes: SCENES.iter().map(|s| s.to_string()).collect(),
    }
}

/// The instruction text of a task, e.g. "open the water bottle".
pub fn task_text(action: u32, object: u32) -> String {
    format!(
        "{} the {}",
        ACTIONS[action as usize].name, OBJECTS[object as usize].name
    )
}
