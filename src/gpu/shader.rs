//! WGSL sources and the one definition of their interfaces.
//!
//! A kernel's interface with the host has three parts, each written once:
//! * **Uniform structs and constants** are defined in Rust with [`wgsl_struct!`] and
//!   [`wgsl_consts!`]; their WGSL declarations are generated from those definitions and put
//!   before the shader's text, so the two sides cannot disagree. (`tests/shaders.rs` also
//!   checks naga's layout of every generated struct against Rust's `repr(C)` offsets.)
//! * **Bindings** are declared in the WGSL (`@group(0) @binding(N) var name: ...`) and bound
//!   from Rust by name ([`crate::gpu::Pipeline::bind_group`]): the numbers exist only in the
//!   shader.
//! * **Shared helpers** (reading channel ranges of a tensor texture, masking padding lanes)
//!   live in `shaders/lib/*.wgsl` and are pulled in with `// #include NAME`.
//!
//! Variants of a shader's text are selected by `// #if NAME` / `// #else` / `// #endif`
//! (device capabilities: subgroup operations must not appear in a module the device cannot
//! compile); specialisation within a variant uses WGSL `override` constants, which cost no new
//! module.

use crate::error::{Error, Result};

/// A WGSL shader and the generated declarations of its interface.
pub struct Shader {
    /// The file name under `shaders/` without `.wgsl`.
    pub name: &'static str,
    pub source: &'static str,
    /// The Rust side of the interface (uniform structs, constants), from which WGSL
    /// declarations are generated.
    pub interface: fn() -> Interface,
}

impl Shader {
    /// The text naga and the driver see for `defines`: the generated interface, then the
    /// source with its includes expanded and its `#if` blocks resolved.
    pub fn compose(&self, defines: &[&str]) -> Result<String> {
        let body = preprocess(self.source, defines).map_err(|e| Error::Gpu(format!("shader '{}': {e}", self.name)))?;
        Ok(format!("// ---- generated from the Rust side of '{}'\n{}// ---- shaders/{}.wgsl\n{body}", self.name, (self.interface)().wgsl(), self.name))
    }

    /// Every combination of the names its `// #if NAME` / `// #if !NAME` directives (and its
    /// includes') test: the variants a device may compile, for tests that check them all.
    pub fn variants(&self) -> Vec<Vec<&'static str>> {
        let mut names: Vec<&'static str> = Vec::new();
        for text in std::iter::once(self.source).chain(INCLUDES.iter().map(|(_, t)| *t)) {
            for line in text.lines() {
                if let Some(cond) = line.trim_start().strip_prefix("// #if ") {
                    let n = cond.trim().trim_start_matches('!').trim();
                    if !names.contains(&n) {
                        names.push(n);
                    }
                }
            }
        }
        names.sort_unstable();
        (0..1u32 << names.len()).map(|mask| names.iter().enumerate().filter(|(i, _)| mask & (1 << i) != 0).map(|(_, n)| *n).collect()).collect()
    }
}

/// Shared WGSL helpers, by the name `// #include NAME` uses (`shaders/lib/NAME.wgsl`).
pub const INCLUDES: &[(&str, &str)] =
    &[("tensor", include_str!("../../shaders/lib/tensor.wgsl")), ("fusion", include_str!("../../shaders/lib/fusion.wgsl")), ("rigid", include_str!("../../shaders/lib/rigid.wgsl")), ("pairs", include_str!("../../shaders/lib/pairs.wgsl"))];

/// Resolves `src`'s directives (comment lines): `// #include NAME` (once per module; nested
/// includes allowed), `// #if NAME`, `// #if !NAME`, `// #else`, `// #endif` (nestable).
pub fn preprocess(src: &str, defines: &[&str]) -> std::result::Result<String, String> {
    let mut out = String::with_capacity(src.len());
    let mut included = Vec::new();
    expand(src, defines, &mut included, &mut out)?;
    Ok(out)
}

fn expand<'a>(src: &'a str, defines: &[&str], included: &mut Vec<&'a str>, out: &mut String) -> std::result::Result<(), String> {
    // one entry per open #if: (this branch is kept, the enclosing block is kept)
    let mut stack: Vec<(bool, bool)> = Vec::new();
    let active = |st: &Vec<(bool, bool)>| st.last().is_none_or(|&(keep, outer)| keep && outer);
    for line in src.lines() {
        let t = line.trim_start();
        if let Some(cond) = t.strip_prefix("// #if ") {
            let cond = cond.trim();
            let (neg, name) = match cond.strip_prefix('!') {
                Some(n) => (true, n.trim()),
                None => (false, cond),
            };
            let outer = active(&stack);
            stack.push((defines.contains(&name) != neg, outer));
        } else if t.starts_with("// #else") {
            let top = stack.last_mut().ok_or("#else without #if")?;
            top.0 = !top.0;
        } else if t.starts_with("// #endif") {
            stack.pop().ok_or("#endif without #if")?;
        } else if !active(&stack) {
            continue;
        } else if let Some(name) = t.strip_prefix("// #include ") {
            let name = name.trim();
            let (n, text) = INCLUDES.iter().find(|(n, _)| *n == name).ok_or_else(|| format!("no include named '{name}'"))?;
            if !included.contains(n) {
                included.push(n);
                expand(text, defines, included, out)?;
            }
        } else {
            out.push_str(line);
            out.push('\n');
        }
    }
    if !stack.is_empty() {
        return Err("unterminated #if".into());
    }
    Ok(())
}

/// A Rust type with a WGSL counterpart of the same layout (host-shareable).
pub trait WgslType {
    fn wgsl() -> String;
}

macro_rules! wgsl_types {
    ($($t:ty => $w:expr),* $(,)?) => {$(
        impl WgslType for $t {
            fn wgsl() -> String {
                $w.to_string()
            }
        }
    )*};
}

wgsl_types!(u32 => "u32", i32 => "i32", f32 => "f32", [u32; 4] => "vec4<u32>", [i32; 4] => "vec4<i32>", [f32; 4] => "vec4<f32>");

/// A value kernels update atomically: `atomic<u32>` (or `atomic<i32>`) in WGSL, where a struct
/// in read-write storage holds it (a kernel's named counters), and the plain value on the host
/// that reads it back.
#[repr(transparent)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Atomic<T>(pub T);

// SAFETY: `repr(transparent)` over a `Pod` value.
unsafe impl<T: bytemuck::Zeroable> bytemuck::Zeroable for Atomic<T> {}
unsafe impl<T: bytemuck::Pod> bytemuck::Pod for Atomic<T> {}

wgsl_types!(Atomic<u32> => "atomic<u32>", Atomic<i32> => "atomic<i32>");

impl<const N: usize> WgslType for [[u32; 4]; N] {
    fn wgsl() -> String {
        format!("array<vec4<u32>, {N}>")
    }
}

impl<const N: usize> WgslType for [[f32; 4]; N] {
    fn wgsl() -> String {
        format!("array<vec4<f32>, {N}>")
    }
}

/// One member of a [`WgslStruct`]: name, WGSL type, byte offset and size in Rust.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Field {
    pub name: &'static str,
    pub ty: String,
    pub offset: usize,
    pub size: usize,
}

/// A `repr(C)` Rust struct whose WGSL declaration is generated from it.
pub trait WgslStruct: bytemuck::Pod {
    const NAME: &'static str;
    fn fields() -> Vec<Field>;
}

/// The Rust side of a shader's interface: its uniform structs and constants.
#[derive(Clone, Debug, Default)]
pub struct Interface {
    pub structs: Vec<(&'static str, Vec<Field>)>,
    pub constants: Vec<(&'static str, Constant)>,
}

impl Interface {
    /// An interface with the struct `T`.
    pub fn of<T: WgslStruct>() -> Interface {
        Interface::default().and::<T>()
    }

    /// This interface and the struct `T`.
    pub fn and<T: WgslStruct>(mut self) -> Interface {
        self.structs.push((T::NAME, T::fields()));
        self
    }

    /// This interface and `constants`.
    pub fn constants(mut self, constants: &[(&'static str, Constant)]) -> Interface {
        self.constants.extend_from_slice(constants);
        self
    }

    /// The WGSL declarations: `struct NAME { field: type, ... }` and `const NAME: type = value;`.
    pub fn wgsl(&self) -> String {
        let mut s = String::new();
        for (name, fields) in &self.structs {
            s.push_str(&format!("struct {name} {{\n"));
            for f in fields {
                s.push_str(&format!("    {}: {},\n", f.name, f.ty));
            }
            s.push_str("}\n");
        }
        for (name, v) in &self.constants {
            s.push_str(&v.wgsl(name));
        }
        s
    }
}

/// Defines a `repr(C)` uniform struct once, for both sides: the Rust struct (`Pod`) and its
/// [`WgslStruct`] implementation, from which the shader's declaration is generated.
///
/// ```ignore
/// wgsl_struct! {
///     /// doc
///     pub(crate) struct Params {
///         /// W, H, D, channels
///         size: [u32; 4],
///     }
/// }
/// ```
macro_rules! wgsl_struct {
    ($(#[$m:meta])* $vis:vis struct $name:ident { $($(#[$fm:meta])* $field:ident : $ty:ty),* $(,)? }) => {
        $(#[$m])*
        #[repr(C)]
        #[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
        $vis struct $name { $($(#[$fm])* pub $field: $ty),* }

        impl $crate::gpu::shader::WgslStruct for $name {
            const NAME: &'static str = stringify!($name);
            fn fields() -> Vec<$crate::gpu::shader::Field> {
                vec![$($crate::gpu::shader::Field {
                    name: stringify!($field),
                    ty: <$ty as $crate::gpu::shader::WgslType>::wgsl(),
                    offset: std::mem::offset_of!($name, $field),
                    size: std::mem::size_of::<$ty>(),
                }),*]
            }
        }
    };
}

/// A constant shared by Rust and WGSL.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Constant {
    U32(u32),
    F32(f32),
    Vec3F32([f32; 3]),
}

impl Constant {
    fn wgsl(&self, name: &str) -> String {
        match self {
            Constant::U32(v) => format!("const {name}: u32 = {v}u;\n"),
            Constant::F32(v) => format!("const {name}: f32 = {v:?};\n"),
            Constant::Vec3F32([x, y, z]) => format!("const {name} = vec3<f32>({x:?}, {y:?}, {z:?});\n"),
        }
    }
}

/// Defines constants once, for both sides: Rust `const`s and a table `$table` of them from
/// which the shader's `const` declarations are generated ([`wgsl_constants`]).
///
/// ```ignore
/// wgsl_consts! { FLAGS: F_RELU: u32 = 1, F_RESIDUAL: u32 = 2 }
/// ```
macro_rules! wgsl_consts {
    ($table:ident : $($(#[$m:meta])* $name:ident : $kind:ident = $value:expr),* $(,)?) => {
        $($(#[$m])* pub const $name: $kind = $value;)*
        /// The constants above, for the generated WGSL.
        pub const $table: &[(&str, $crate::gpu::shader::Constant)] = &[$((stringify!($name), $crate::gpu::shader::wgsl_consts!(@scalar $kind $name))),*];
    };
    (@scalar u32 $name:ident) => { $crate::gpu::shader::Constant::U32($name) };
    (@scalar f32 $name:ident) => { $crate::gpu::shader::Constant::F32($name) };
}

// Both macros are the crate's own, by their module's path (`crate::gpu::shader::wgsl_struct`).
pub(crate) use {wgsl_consts, wgsl_struct};
