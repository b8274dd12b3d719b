//! Kernel parameters: each kernel's uniform (binding 0) is a `#[repr(C)]`
//! Pod struct declared with [`params!`](crate::params), which also records the
//! struct's WGSL name and each member's name, offset and size. The test
//! `tests/params_layout.rs` compares that record with naga's reflection of
//! every kernel, so a Rust struct and its WGSL twin cannot drift apart.

/// One member of a parameter struct: its name, byte offset and byte size.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Field {
    /// The member's name, the same in Rust and WGSL.
    pub name: &'static str,
    /// Byte offset from the start of the struct.
    pub offset: u32,
    /// Byte size.
    pub size: u32,
}

/// What the layout test compares with the WGSL struct.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layout {
    /// The WGSL struct's name (`Params`, `ChainParams`, ...).
    pub wgsl_name: &'static str,
    /// The Rust struct's name, for messages.
    pub rust_name: &'static str,
    /// Size in bytes (the WGSL struct's span); 0 for [`NoParams`].
    pub size: u32,
    /// The members in declaration order.
    pub fields: &'static [Field],
}

/// A kernel's uniform parameters, uploaded as their bytes to binding 0.
pub trait Params: bytemuck::Pod {
    /// The struct's layout, for the test against its WGSL twin.
    const LAYOUT: &'static Layout;
}

/// The parameters of a kernel that binds no uniform: nothing is uploaded
/// and binding 0 is left out.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, bytemuck::Pod, bytemuck::Zeroable)]
pub struct NoParams;

impl Params for NoParams {
    const LAYOUT: &'static Layout = &Layout {
        wgsl_name: "",
        rust_name: "NoParams",
        size: 0,
        fields: &[],
    };
}

/// Declares a kernel's parameter struct and its [`Params`] layout:
///
/// ```text
/// params! {
///     /// Parameters of `kernels/softmax_backward.wgsl`.
///     pub(crate) struct SoftmaxBackwardParams = Params {
///         rows: u32,
///         n: u32,
///         log: u32,
///         pad: u32,
///     }
/// }
/// ```
///
/// The name after `=` is the WGSL struct's; the members, padding included,
/// are named as in WGSL. `array<vec4<u32>, N>` members are `[u32; 4 * N]`
/// (same bytes; the test checks the offsets).
#[macro_export]
#[doc(hidden)]
macro_rules! params {
    ($(#[$meta:meta])* $vis:vis struct $name:ident = $wgsl:ident {
        $($(#[$fmeta:meta])* $field:ident : $ty:ty),* $(,)?
    }) => {
        $(#[$meta])*
        #[repr(C)]
        #[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
        // The GPU reads the fields; Rust only writes them.
        #[allow(dead_code)]
        $vis struct $name {
            $($(#[$fmeta])* pub $field: $ty),*
        }

        impl $crate::runtime::params::Params for $name {
            const LAYOUT: &'static $crate::runtime::params::Layout =
                &$crate::runtime::params::Layout {
                    wgsl_name: stringify!($wgsl),
                    rust_name: stringify!($name),
                    size: ::core::mem::size_of::<$name>() as u32,
                    fields: &[$($crate::runtime::params::Field {
                        name: stringify!($field),
                        offset: ::core::mem::offset_of!($name, $field) as u32,
                        size: ::core::mem::size_of::<$ty>() as u32,
                    }),*],
                };
        }
    };
}
