//! The WGSL kernels of `shaders/`, their bind group layouts and the f32/f64 preprocessing.
//!
//! Each kernel is one file written against `real`, `real2`, `real4` (arithmetic) and
//! `pos`, `pos2` (stored positions); [`source`] appends a generated preamble that defines
//! those aliases for one [`Variant`], the structs shared
//! with Rust ([`GpuCurve`], [`GpuState`], the real-valued [`curve_real`] and [`diag`]
//! records), the status codes of [`Status`] and the few helpers WGSL lacks (`is_finite`,
//! `is_nan`, `real_infinity`). WGSL declarations may come in any order, so appending keeps
//! the line numbers of the kernel file in every naga message.
//!
//! Each kernel's bindings are declared once, here, as an ordered list ([`Kernel::bindings`],
//! list index = `@binding`), and the tests check every shader against its list with naga.
//!
//! On f64 the kernels use only `+ - * /`, `sqrt`, `abs`, `select` and comparisons:
//! lavapipe returns garbage for f64 transcendentals (PLATFORM.md). Finiteness is tested on
//! the bit pattern, because the shader compiler may fold `x != x` to `false`.

use bytemuck::{Pod, Zeroable};

use crate::kernels::solve::SINGULAR_FACTOR;
use crate::model::real::Precision;
use crate::model::status::Status;

/// Invocations per workgroup of every kernel.
pub const WORKGROUP_SIZE: u32 = 64;

/// Per-curve batch layout (WGSL `Curve`): where its nodes are and how far it may go.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct GpuCurve {
    /// Index of node 0 of the curve in the flat node arrays.
    pub offset: u32,
    /// Node count `J`.
    pub nodes: u32,
    /// Steps to the curve's end time.
    pub steps: u32,
    /// Steps the curve must have completed at the end of the current `advance`.
    pub stop: u32,
}

/// Per-curve step counter and status (WGSL `State`), as in `CurveState`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct GpuState {
    pub step: u32,
    /// A [`Status`] code.
    pub status: u32,
    pub status_step: u32,
    pub pad: u32,
}

/// Field indices of the per-curve real parameters (WGSL `CurveReal`, four `real`s).
pub mod curve_real {
    pub const TAU: usize = 0;
    /// `max(extinction_area_fraction * A_0, 4 pi tau)`, computed on the host in the run's
    /// precision exactly as `cpu::update::classify` computes it.
    pub const EXTINCT_BELOW: usize = 1;
    pub const MIN_EDGE_FRACTION: usize = 2;
    pub const LEN: usize = 4;
}

/// Field indices of the per-curve diagnostics (WGSL `Diagnostics`, eight `real`s).
pub mod diag {
    pub const AREA: usize = 0;
    pub const LENGTH: usize = 1;
    pub const MIN_EDGE: usize = 2;
    pub const MAX_EDGE: usize = 3;
    pub const MAX_CURVATURE: usize = 4;
    pub const MAX_MESH_RATIO: usize = 5;
    pub const LEN: usize = 8;
}

/// WGSL text of the shared structs; the field order is the one of the Rust mirrors above.
const STRUCTS: &str = "
struct Curve { offset: u32, nodes: u32, steps: u32, stop: u32 }
struct State { step: u32, status: u32, status_step: u32, pad: u32 }
struct CurveReal { tau: real, extinct_below: real, min_edge_fraction: real, pad: real }
struct Diagnostics {
    area: real, length: real, min_edge: real, max_edge: real,
    max_curvature: real, max_mesh_ratio: real, pad0: real, pad1: real,
}
";

/// The kernels: `assemble`, `solve`, `update` make one time step in three dispatches;
/// `step` is their fusion into one (the default, see `cpu::step`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kernel {
    Assemble,
    Solve,
    Update,
    Step,
}

/// One entry of a bind group layout: the WGSL variable name and whether it is written.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Binding {
    pub name: &'static str,
    pub read_only: bool,
}

const fn ro(name: &'static str) -> Binding {
    Binding {
        name,
        read_only: true,
    }
}

const fn rw(name: &'static str) -> Binding {
    Binding {
        name,
        read_only: false,
    }
}

impl Kernel {
    pub const ALL: [Kernel; 4] = [
        Kernel::Assemble,
        Kernel::Solve,
        Kernel::Update,
        Kernel::Step,
    ];
    /// One time step as three dispatches.
    pub const UNFUSED: [Kernel; 3] = [Kernel::Assemble, Kernel::Solve, Kernel::Update];
    /// One time step as one dispatch.
    pub const FUSED: [Kernel; 1] = [Kernel::Step];

    pub fn name(self) -> &'static str {
        match self {
            Kernel::Assemble => "assemble",
            Kernel::Solve => "solve",
            Kernel::Update => "update",
            Kernel::Step => "step",
        }
    }

    /// The file in `shaders/`.
    pub fn file(self) -> &'static str {
        match self {
            Kernel::Assemble => "shaders/assemble.wgsl",
            Kernel::Solve => "shaders/solve.wgsl",
            Kernel::Update => "shaders/update.wgsl",
            Kernel::Step => "shaders/step.wgsl",
        }
    }

    /// The kernel's WGSL without the preamble.
    pub fn text(self) -> &'static str {
        match self {
            Kernel::Assemble => include_str!("../../shaders/assemble.wgsl"),
            Kernel::Solve => include_str!("../../shaders/solve.wgsl"),
            Kernel::Update => include_str!("../../shaders/update.wgsl"),
            Kernel::Step => include_str!("../../shaders/step.wgsl"),
        }
    }

    /// The storage buffers of group 0, in `@binding` order: the batch description first,
    /// then the arguments of the CPU port in its order.
    pub fn bindings(self) -> &'static [Binding] {
        const ASSEMBLE: &[Binding] = &[
            ro("curves"),
            ro("curve_real"),
            ro("state"),
            ro("node_curve"),
            ro("x"),
            rw("diag"),
            rw("rhs"),
        ];
        const SOLVE: &[Binding] = &[
            ro("curves"),
            rw("state"),
            ro("diag"),
            ro("rhs"),
            rw("sinv"),
            rw("z"),
            rw("d"),
        ];
        const UPDATE: &[Binding] = &[
            ro("curves"),
            ro("curve_real"),
            rw("state"),
            rw("diagnostics"),
            rw("x"),
            ro("d"),
        ];
        const STEP: &[Binding] = &[
            ro("curves"),
            ro("curve_real"),
            rw("state"),
            rw("diagnostics"),
            rw("x"),
            rw("sinv"),
            rw("z"),
            rw("d"),
        ];
        match self {
            Kernel::Assemble => ASSEMBLE,
            Kernel::Solve => SOLVE,
            Kernel::Update => UPDATE,
            Kernel::Step => STEP,
        }
    }

    /// Whether the kernel is built for `variant`: the unfused kernels store positions in
    /// the arithmetic precision, only `step` has the f64-positions variant.
    pub fn supports(self, variant: Variant) -> bool {
        self == Kernel::Step || variant.real == variant.positions
    }

    /// Whether the kernel runs one invocation per node (else one per curve).
    pub fn per_node(self) -> bool {
        matches!(self, Kernel::Assemble)
    }
}

/// The precisions a kernel is built for: `real` for all arithmetic, `pos` for the stored
/// positions (the same, or f64 positions with f32 arithmetic).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Variant {
    pub real: Precision,
    pub positions: Precision,
}

impl Variant {
    pub const F32: Variant = Variant {
        real: Precision::F32,
        positions: Precision::F32,
    };
    pub const F64: Variant = Variant {
        real: Precision::F64,
        positions: Precision::F64,
    };
    /// f32 arithmetic, f64 positions (only the fused `step` kernel).
    pub const F32_F64_POSITIONS: Variant = Variant {
        real: Precision::F32,
        positions: Precision::F64,
    };
    pub const ALL: [Variant; 3] = [Variant::F32, Variant::F64, Variant::F32_F64_POSITIONS];

    pub fn new(real: Precision, positions: Precision) -> Option<Variant> {
        Variant::ALL
            .into_iter()
            .find(|v| v.real == real && v.positions == positions)
    }

    /// Index in [`Variant::ALL`].
    pub fn index(self) -> usize {
        Variant::ALL.iter().position(|v| *v == self).unwrap_or(0)
    }

    pub fn needs_f64(self) -> bool {
        self.real == Precision::F64 || self.positions == Precision::F64
    }

    pub fn name(self) -> String {
        if self.real == self.positions {
            self.real.name().to_string()
        } else {
            format!("{} with {} positions", self.real, self.positions)
        }
    }
}

impl std::fmt::Display for Variant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.name())
    }
}

/// The preamble for one variant (see the module docs).
pub fn preamble(variant: Variant) -> String {
    let precision = variant.real;
    let ty = precision.name();
    let pos = variant.positions.name();
    // 64 eps of the precision, printed exactly (Rust prints the shortest round-trip
    // decimal, and naga converts the abstract literal to the nearest `real`).
    let singular = match precision {
        Precision::F32 => format!("{:e}", SINGULAR_FACTOR as f32 * f32::EPSILON),
        Precision::F64 => format!("{:e}", SINGULAR_FACTOR * f64::EPSILON),
    };
    // Exponent bits all ones <=> inf or NaN; NaN has a non-zero mantissa as well.
    let bits = match precision {
        Precision::F32 => {
            "fn is_finite(v: real) -> bool { return (bitcast<u32>(v) & 0x7f800000u) != 0x7f800000u; }
fn is_nan(v: real) -> bool { return (bitcast<u32>(v) & 0x7fffffffu) > 0x7f800000u; }
fn real_infinity() -> real { return bitcast<f32>(0x7f800000u); }"
        }
        Precision::F64 => {
            "fn is_finite(v: real) -> bool {
    return (bitcast<u64>(v) & 0x7ff0000000000000lu) != 0x7ff0000000000000lu;
}
fn is_nan(v: real) -> bool { return (bitcast<u64>(v) & 0x7ffffffffffffffflu) > 0x7ff0000000000000lu; }
fn real_infinity() -> real { return bitcast<f64>(0x7ff0000000000000lu); }"
        }
    };
    let mut statuses = String::new();
    for s in Status::ALL {
        statuses.push_str(&format!(
            "const STATUS_{}: u32 = {}u;\n",
            status_const_name(s),
            s.code()
        ));
    }
    format!(
        "
// ---- preamble generated by src/gpu/shaders.rs for {variant} ----
alias real = {ty};
alias real2 = vec2<{ty}>;
alias real4 = vec4<{ty}>;
alias pos = {pos};
alias pos2 = vec2<{pos}>;
const WORKGROUP_SIZE: u32 = {WORKGROUP_SIZE}u;
{statuses}{STRUCTS}
{bits}
// SINGULAR_FACTOR * eps (cpu::solve::SINGULAR_FACTOR).
fn singular_factor_eps() -> real {{ return real({singular}); }}
"
    )
}

fn status_const_name(s: Status) -> &'static str {
    match s {
        Status::Running => "RUNNING",
        Status::Done => "DONE",
        Status::Extinct => "EXTINCT",
        Status::NonFinite => "NON_FINITE",
        Status::EdgeCollapse => "EDGE_COLLAPSE",
        Status::Singular => "SINGULAR",
        Status::Interrupted => "INTERRUPTED",
    }
}

/// The full WGSL of `kernel` in `variant`: the file, then the preamble.
pub fn source(kernel: Kernel, variant: Variant) -> String {
    format!("{}\n{}", kernel.text(), preamble(variant))
}

/// Parses and validates one kernel with naga; the error names the file and line.
pub fn validate(kernel: Kernel, variant: Variant) -> Result<naga::Module, String> {
    use naga::valid::{Capabilities, ValidationFlags, Validator};
    let src = source(kernel, variant);
    let path = format!("{} ({variant})", kernel.file());
    let module =
        naga::front::wgsl::parse_str(&src).map_err(|e| e.emit_to_string_with_path(&src, &path))?;
    let caps = if variant.needs_f64() {
        Capabilities::FLOAT64 | Capabilities::SHADER_INT64
    } else {
        Capabilities::empty()
    };
    Validator::new(ValidationFlags::all(), caps)
        .validate(&module)
        .map_err(|e| e.emit_to_string_with_path(&src, &path))?;
    Ok(module)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kernel_validates_in_both_precisions() {
        let mut failures = Vec::new();
        for k in Kernel::ALL {
            for v in Variant::ALL.into_iter().filter(|v| k.supports(*v)) {
                if let Err(e) = validate(k, v) {
                    failures.push(e);
                }
            }
        }
        assert!(failures.is_empty(), "{}", failures.join("\n"));
    }

    #[test]
    fn preamble_defines_real_per_precision() {
        let f32_src = source(Kernel::Solve, Variant::F32);
        let f64_src = source(Kernel::Solve, Variant::F64);
        let mixed = source(Kernel::Step, Variant::F32_F64_POSITIONS);
        assert!(f32_src.contains("alias real = f32;") && f32_src.contains("alias pos = f32;"));
        assert!(f64_src.contains("alias real = f64;") && f64_src.contains("alias pos = f64;"));
        assert!(mixed.contains("alias real = f32;") && mixed.contains("alias pos = f64;"));
        // The kernel file itself names no precision: one source for both.
        for k in Kernel::ALL {
            for (i, line) in k.text().lines().enumerate() {
                let code = line.split("//").next().unwrap_or("");
                assert!(
                    !code.contains("f32") && !code.contains("f64"),
                    "{}:{} names a precision",
                    k.file(),
                    i + 1
                );
            }
        }
        // The kernel comes first, so naga's line numbers are the file's.
        assert!(f64_src.starts_with(Kernel::Solve.text()));
    }

    #[test]
    fn broken_shader_error_names_file_and_line() {
        let src = format!(
            "fn f() -> real {{ return 1.0 +; }}\n{}",
            preamble(Variant::F32)
        );
        let err = naga::front::wgsl::parse_str(&src)
            .map(|_| ())
            .map_err(|e| e.emit_to_string_with_path(&src, "shaders/broken.wgsl"))
            .unwrap_err();
        assert!(err.contains("shaders/broken.wgsl:1:"), "{err}");
    }

    #[test]
    fn bindings_match_the_declared_lists() {
        for k in Kernel::ALL {
            let module = validate(k, Variant::F64).unwrap();
            let mut found: Vec<(u32, String, bool)> = module
                .global_variables
                .iter()
                .filter_map(|(_, g)| {
                    let b = g.binding.as_ref()?;
                    assert_eq!(
                        b.group,
                        0,
                        "{}: {}",
                        k.file(),
                        g.name.as_deref().unwrap_or("")
                    );
                    let read_only = match g.space {
                        naga::AddressSpace::Storage { access } => {
                            !access.contains(naga::StorageAccess::STORE)
                        }
                        _ => panic!("{}: only storage buffers are used", k.file()),
                    };
                    Some((b.binding, g.name.clone().unwrap_or_default(), read_only))
                })
                .collect();
            found.sort();
            let expected: Vec<(u32, String, bool)> = k
                .bindings()
                .iter()
                .enumerate()
                .map(|(i, b)| (i as u32, b.name.to_string(), b.read_only))
                .collect();
            assert_eq!(found, expected, "{}", k.file());
        }
    }

    /// The WGSL structs have the layout of their Rust mirrors in both precisions.
    #[test]
    fn struct_layouts_match_rust() {
        for p in [Precision::F32, Precision::F64] {
            let v = Variant::new(p, p).unwrap();
            let module = validate(Kernel::Update, v).unwrap();
            let real = match p {
                Precision::F32 => 4u32,
                Precision::F64 => 8,
            };
            let mut seen = 0;
            for (_, ty) in module.types.iter() {
                let naga::TypeInner::Struct { members, span } = &ty.inner else {
                    continue;
                };
                let offsets: Vec<(String, u32)> = members
                    .iter()
                    .map(|m| (m.name.clone().unwrap_or_default(), m.offset))
                    .collect();
                let name = ty.name.as_deref().unwrap_or("");
                let fields = |names: &[&str], size: u32| -> Vec<(String, u32)> {
                    names
                        .iter()
                        .enumerate()
                        .map(|(i, n)| (n.to_string(), i as u32 * size))
                        .collect()
                };
                match name {
                    "Curve" => {
                        assert_eq!(*span as usize, std::mem::size_of::<GpuCurve>());
                        assert_eq!(
                            offsets,
                            vec![
                                (
                                    "offset".into(),
                                    std::mem::offset_of!(GpuCurve, offset) as u32
                                ),
                                ("nodes".into(), std::mem::offset_of!(GpuCurve, nodes) as u32),
                                ("steps".into(), std::mem::offset_of!(GpuCurve, steps) as u32),
                                ("stop".into(), std::mem::offset_of!(GpuCurve, stop) as u32),
                            ]
                        );
                    }
                    "State" => {
                        assert_eq!(*span as usize, std::mem::size_of::<GpuState>());
                        assert_eq!(
                            offsets,
                            vec![
                                ("step".into(), std::mem::offset_of!(GpuState, step) as u32),
                                (
                                    "status".into(),
                                    std::mem::offset_of!(GpuState, status) as u32
                                ),
                                (
                                    "status_step".into(),
                                    std::mem::offset_of!(GpuState, status_step) as u32
                                ),
                                ("pad".into(), std::mem::offset_of!(GpuState, pad) as u32),
                            ]
                        );
                    }
                    "CurveReal" => {
                        assert_eq!(*span, curve_real::LEN as u32 * real);
                        let f = fields(&["tau", "extinct_below", "min_edge_fraction"], real);
                        assert_eq!(&offsets[..3], &f[..]);
                        assert_eq!(offsets[curve_real::TAU].1, curve_real::TAU as u32 * real);
                        assert_eq!(
                            offsets[curve_real::EXTINCT_BELOW].0,
                            "extinct_below".to_string()
                        );
                        assert_eq!(
                            offsets[curve_real::MIN_EDGE_FRACTION].0,
                            "min_edge_fraction"
                        );
                    }
                    "Diagnostics" => {
                        assert_eq!(*span, diag::LEN as u32 * real);
                        let names = [
                            (diag::AREA, "area"),
                            (diag::LENGTH, "length"),
                            (diag::MIN_EDGE, "min_edge"),
                            (diag::MAX_EDGE, "max_edge"),
                            (diag::MAX_CURVATURE, "max_curvature"),
                            (diag::MAX_MESH_RATIO, "max_mesh_ratio"),
                        ];
                        for (i, n) in names {
                            assert_eq!(offsets[i], (n.to_string(), i as u32 * real));
                        }
                    }
                    _ => continue,
                }
                seen += 1;
            }
            assert_eq!(seen, 4, "all four shared structs checked ({p})");
        }
    }
}
