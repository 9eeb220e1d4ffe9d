//! The WGSL kernels of `shaders/`, their bind group layouts and the f32/f64 preprocessing.
//!
//! Each kernel is one file written against `real`, `real2`, `real4` (arithmetic) and
//! `pos`, `pos2` (stored positions). What several kernels share (the assembly formulas,
//! the 2x2 block algebra of the solve, the diagnostics and status rules) lives once in
//! `shaders/shared/*.wgsl`, pulled into a kernel by a line `//!include shared/<file>.wgsl`
//! ([`INCLUDE`], resolved here at load time from [`SHARED`], each file once). [`source`]
//! then appends a generated preamble that defines the aliases for one [`Variant`], the
//! structs shared with Rust ([`GpuCurve`], [`GpuState`], the real-valued [`curve_real`] and
//! [`diag`] records), the status codes of [`Status`] and the few helpers WGSL lacks
//! (`is_finite`, `is_nan`, `real_infinity`). [`Assembled`] keeps the origin of every line,
//! so a naga message names `shaders/<file>:<line>` of the file the error is in.
//!
//! Each kernel's bindings are declared once, here, as an ordered list ([`Kernel::bindings`],
//! list index = `@binding`); [`bindings_wgsl`] writes the WGSL declarations from it, and
//! the tests check every assembled shader's bindings against the list with naga.
//!
//! On f64 the kernels use only `+ - * /`, `sqrt`, `abs`, `select` and comparisons:
//! lavapipe returns garbage for f64 transcendentals (PLATFORM.md). Finiteness is tested on
//! the bit pattern, because the shader compiler may fold `x != x` to `false`.

use bytemuck::{Pod, Zeroable};

use crate::kernels::solve::SINGULAR_FACTOR;
use crate::model::real::{Positions, Precision};
use crate::model::status::Status;

/// Invocations per workgroup of every kernel.
pub const WORKGROUP_SIZE: u32 = 64;

/// Per-curve batch layout (WGSL `Curve`): where its nodes are and how far it may go.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct GpuCurve {
    /// Index of node 0 of the curve in the flat node arrays.
    pub offset: u32,
    /// Node `j` is at `offset + j * stride` (`kernels::layout`: 1 for a curve on its own,
    /// the group's curve count for curves interleaved node-major).
    pub stride: u32,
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
    /// precision exactly as `model::record::classify` computes it; `-inf` for the flows
    /// that keep the area (a curve of theirs cannot be extinct).
    pub const EXTINCT_BELOW: usize = 1;
    pub const MIN_EDGE_FRACTION: usize = 2;
    /// The curvature's offset: 0 for mean curvature flow, `F` for the forced flow (set by
    /// the host), `kbar` of the last step for the area-preserving flow (written by
    /// `conserve`, read by `update`).
    pub const OFFSET: usize = 3;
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
struct Curve { offset: u32, stride: u32, nodes: u32, steps: u32, stop: u32 }
struct State { step: u32, status: u32, status_step: u32, pad: u32 }
struct CurveReal { tau: real, extinct_below: real, min_edge_fraction: real, offset: real }
struct Diagnostics {
    area: real, length: real, min_edge: real, max_edge: real,
    max_curvature: real, max_mesh_ratio: real, pad0: real, pad1: real,
}
";

/// The kernels: `assemble`, `solve`, `update` make one time step of mean curvature flow
/// in three dispatches; `step` is their fusion into one (the default, see
/// `kernels::step`). The other flows of SPEC §7: `assemble_forced` and `step_forced` are
/// `assemble.wgsl` and `step.wgsl` built with the forcing term (`shared/flow.wgsl` stands
/// for `flow_forced.wgsl` in them, for `flow_mcf.wgsl` everywhere else); `conserve` is the
/// area-preserving correction between `solve` and `update`; `diffusion` is the whole
/// curve-diffusion step. Which kernels make a step of which flow, in which order, is
/// `kernels::sequence::Sequence`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kernel {
    Assemble,
    Solve,
    Update,
    Step,
    AssembleForced,
    StepForced,
    Conserve,
    Diffusion,
}

/// One entry of a bind group layout: the WGSL variable name and whether it is written.
/// The kernel files do not declare their bindings: [`bindings_wgsl`] generates the
/// declarations from this list, so it is the only place a binding is named.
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
    pub const ALL: [Kernel; 8] = [
        Kernel::Assemble,
        Kernel::Solve,
        Kernel::Update,
        Kernel::Step,
        Kernel::AssembleForced,
        Kernel::StepForced,
        Kernel::Conserve,
        Kernel::Diffusion,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Kernel::Assemble => "assemble",
            Kernel::Solve => "solve",
            Kernel::Update => "update",
            Kernel::Step => "step",
            Kernel::AssembleForced => "assemble_forced",
            Kernel::StepForced => "step_forced",
            Kernel::Conserve => "conserve",
            Kernel::Diffusion => "diffusion",
        }
    }

    /// The file in `shaders/`.
    pub fn file(self) -> &'static str {
        match self {
            Kernel::Assemble | Kernel::AssembleForced => "shaders/assemble.wgsl",
            Kernel::Solve => "shaders/solve.wgsl",
            Kernel::Update => "shaders/update.wgsl",
            Kernel::Step | Kernel::StepForced => "shaders/step.wgsl",
            Kernel::Conserve => "shaders/conserve.wgsl",
            Kernel::Diffusion => "shaders/diffusion.wgsl",
        }
    }

    /// The kernel's WGSL without the preamble.
    pub fn text(self) -> &'static str {
        match self {
            Kernel::Assemble | Kernel::AssembleForced => {
                include_str!("../../shaders/assemble.wgsl")
            }
            Kernel::Solve => include_str!("../../shaders/solve.wgsl"),
            Kernel::Update => include_str!("../../shaders/update.wgsl"),
            Kernel::Step | Kernel::StepForced => include_str!("../../shaders/step.wgsl"),
            Kernel::Conserve => include_str!("../../shaders/conserve.wgsl"),
            Kernel::Diffusion => include_str!("../../shaders/diffusion.wgsl"),
        }
    }

    /// Whether the kernel is built with the forcing term (`shared/flow.wgsl` =
    /// `flow_forced.wgsl`).
    pub fn forced(self) -> bool {
        matches!(self, Kernel::AssembleForced | Kernel::StepForced)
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
            rw("d"),
        ];
        // Eight storage buffers at most: the number every adapter must allow per stage.
        const CONSERVE: &[Binding] = &[
            ro("curves"),
            rw("curve_real"),
            rw("state"),
            ro("x"),
            ro("sinv"),
            ro("z"),
            rw("d"),
            rw("dw"),
        ];
        const DIFFUSION: &[Binding] = &[
            ro("curves"),
            ro("curve_real"),
            rw("state"),
            rw("diagnostics"),
            rw("x"),
            rw("elim"),
        ];
        match self {
            Kernel::Assemble | Kernel::AssembleForced => ASSEMBLE,
            Kernel::Solve => SOLVE,
            Kernel::Update => UPDATE,
            Kernel::Step | Kernel::StepForced => STEP,
            Kernel::Conserve => CONSERVE,
            Kernel::Diffusion => DIFFUSION,
        }
    }

    /// Whether the kernel runs one invocation per node (else one per curve).
    pub fn per_node(self) -> bool {
        matches!(self, Kernel::Assemble | Kernel::AssembleForced)
    }
}

/// Where the step kernels (`step`, `step_forced`) keep the per-node arrays `x`, `sinv` and
/// `d`: in storage buffers (every adapter; `shared/nodes_buffer.wgsl`), or in read-write
/// storage textures, one texel per element ([`NODE_TEXTURE_WIDTH`] texels a row,
/// `shared/nodes_texture.wgsl`; f32 arithmetic only). The values are the same bits either
/// way. Textures are for software adapters: lavapipe turns every storage-buffer load at a
/// lane-varying address into a loop over its lanes with a store-forwarding stall per lane,
/// and a read-write storage texture loads and stores an element for a quarter to a half
/// of that (measured: docs/gpu.md, `examples/lavapipe_loads.rs`). Every other kernel
/// binds buffers only.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum NodeStorage {
    Buffers,
    Textures,
}

impl NodeStorage {
    pub const ALL: [NodeStorage; 2] = [NodeStorage::Buffers, NodeStorage::Textures];

    /// The name in `BGN_GPU_NODE_STORAGE` and in messages.
    pub fn name(self) -> &'static str {
        match self {
            NodeStorage::Buffers => "buffers",
            NodeStorage::Textures => "textures",
        }
    }

    pub fn parse(s: &str) -> Option<NodeStorage> {
        NodeStorage::ALL.into_iter().find(|n| n.name() == s.trim())
    }
}

/// Texels a row of a node texture; node `i` is texel `(i mod W, i / W)`.
pub const NODE_TEXTURE_WIDTH: u32 = 1 << NODE_TEXTURE_SHIFT;
const NODE_TEXTURE_SHIFT: u32 = 12;

/// The storage-texture formats of the node textures: each texel holds one element with
/// the element's bytes, so a copy between a node buffer and its texture is byte-exact.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TexelFormat {
    Rg32Float,
    Rgba32Float,
    Rgba32Uint,
}

impl TexelFormat {
    pub const ALL: [TexelFormat; 3] = [
        TexelFormat::Rg32Float,
        TexelFormat::Rgba32Float,
        TexelFormat::Rgba32Uint,
    ];

    /// The WGSL texel format name.
    pub fn wgsl(self) -> &'static str {
        match self {
            TexelFormat::Rg32Float => "rg32float",
            TexelFormat::Rgba32Float => "rgba32float",
            TexelFormat::Rgba32Uint => "rgba32uint",
        }
    }

    pub fn bytes(self) -> u32 {
        match self {
            TexelFormat::Rg32Float => 8,
            TexelFormat::Rgba32Float | TexelFormat::Rgba32Uint => 16,
        }
    }
}

impl Kernel {
    /// The texel format of binding `name` of this kernel when it is built with `storage`
    /// in `variant`; `None`: the binding is a storage buffer.
    pub fn texel_format(
        self,
        name: &str,
        variant: Variant,
        storage: NodeStorage,
    ) -> Option<TexelFormat> {
        if storage != NodeStorage::Textures
            || !matches!(self, Kernel::Step | Kernel::StepForced)
            || variant.real != Precision::F32
        {
            return None;
        }
        match name {
            "x" => Some(match variant.positions {
                Positions::F32 => TexelFormat::Rg32Float,
                Positions::F64 | Positions::Fixed => TexelFormat::Rgba32Uint,
            }),
            "sinv" => Some(TexelFormat::Rgba32Float),
            "d" => Some(TexelFormat::Rg32Float),
            _ => None,
        }
    }
}

/// The precisions a kernel is built for: `real` for all arithmetic, `positions` for how
/// node positions are stored and area and length summed (`kernels::position`): plainly
/// in `real`, or with f32 arithmetic in f64 or in fixed point.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Variant {
    pub real: Precision,
    pub positions: Positions,
}

impl Variant {
    pub const F32: Variant = Variant {
        real: Precision::F32,
        positions: Positions::F32,
    };
    pub const F64: Variant = Variant {
        real: Precision::F64,
        positions: Positions::F64,
    };
    /// f32 arithmetic, f64 positions.
    pub const F32_F64_POSITIONS: Variant = Variant {
        real: Precision::F32,
        positions: Positions::F64,
    };
    /// f32 arithmetic, fixed-point positions.
    pub const F32_FIXED_POSITIONS: Variant = Variant {
        real: Precision::F32,
        positions: Positions::Fixed,
    };
    pub const ALL: [Variant; 4] = [
        Variant::F32,
        Variant::F64,
        Variant::F32_F64_POSITIONS,
        Variant::F32_FIXED_POSITIONS,
    ];

    pub fn new(real: Precision, positions: Positions) -> Option<Variant> {
        Variant::ALL
            .into_iter()
            .find(|v| v.real == real && v.positions == positions)
    }

    /// Index in [`Variant::ALL`].
    pub fn index(self) -> usize {
        Variant::ALL.iter().position(|v| *v == self).unwrap_or(0)
    }

    /// Whether positions are stored in the arithmetic precision.
    pub fn is_plain(self) -> bool {
        self.positions.is_plain(self.real)
    }

    pub fn needs_f64(self) -> bool {
        self.real == Precision::F64 || self.positions == Positions::F64
    }

    pub fn name(self) -> String {
        if self.is_plain() {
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
    // Float positions are `pos2 = vec2<pos>`; fixed point is two u32 words per coordinate.
    let positions = match variant.positions {
        Positions::F32 | Positions::F64 => {
            let p = variant.positions.name();
            format!("alias pos = {p};\nalias pos2 = vec2<{p}>;")
        }
        Positions::Fixed => "alias pos2 = vec4<u32>;".to_string(),
    };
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
// ---- preamble generated by src/kernels/wgsl.rs for {variant} ----
alias real = {ty};
alias real2 = vec2<{ty}>;
alias real4 = vec4<{ty}>;
{positions}
const WORKGROUP_SIZE: u32 = {WORKGROUP_SIZE}u;
{statuses}{STRUCTS}
{bits}
// SINGULAR_FACTOR * eps (kernels::solve::SINGULAR_FACTOR).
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
        Status::SelfIntersection => "SELF_INTERSECTION",
    }
}

/// The WGSL element type of the batch buffer `name` (every buffer is an array of it).
pub fn element_type(name: &str) -> &'static str {
    match name {
        "curves" => "Curve",
        "curve_real" => "CurveReal",
        "state" => "State",
        "diagnostics" => "Diagnostics",
        "node_curve" => "u32",
        "x" => "pos2",
        "diag" | "sinv" | "z" | "elim" => "real4",
        "rhs" | "d" | "dw" => "real2",
        other => panic!("no batch buffer named {other}"),
    }
}

/// The `@group(0) @binding(i)` declarations of `kernel`, generated from
/// [`Kernel::bindings`] (list index = `@binding`).
pub fn bindings_wgsl(kernel: Kernel, variant: Variant, storage: NodeStorage) -> String {
    let mut s = String::new();
    for (i, b) in kernel.bindings().iter().enumerate() {
        let access = if b.read_only { "read" } else { "read_write" };
        if let Some(f) = kernel.texel_format(b.name, variant, storage) {
            s.push_str(&format!(
                "@group(0) @binding({i}) var {}: texture_storage_2d<{}, {access}>;\n",
                b.name,
                f.wgsl()
            ));
            continue;
        }
        s.push_str(&format!(
            "@group(0) @binding({i}) var<storage, {access}> {}: array<{}>;\n",
            b.name,
            element_type(b.name)
        ));
    }
    s
}

/// The shared WGSL files of `shaders/shared/` that kernels include, by the path an
/// include directive names (relative to `shaders/`).
pub const SHARED: &[(&str, &str)] = &[
    (
        "shared/batch.wgsl",
        include_str!("../../shaders/shared/batch.wgsl"),
    ),
    (
        "shared/position_float.wgsl",
        include_str!("../../shaders/shared/position_float.wgsl"),
    ),
    (
        "shared/position_fixed.wgsl",
        include_str!("../../shaders/shared/position_fixed.wgsl"),
    ),
    (
        "shared/per_curve.wgsl",
        include_str!("../../shaders/shared/per_curve.wgsl"),
    ),
    (
        "shared/assembly.wgsl",
        include_str!("../../shaders/shared/assembly.wgsl"),
    ),
    (
        "shared/algebra.wgsl",
        include_str!("../../shaders/shared/algebra.wgsl"),
    ),
    (
        "shared/pivot.wgsl",
        include_str!("../../shaders/shared/pivot.wgsl"),
    ),
    (
        "shared/fail.wgsl",
        include_str!("../../shaders/shared/fail.wgsl"),
    ),
    (
        "shared/record.wgsl",
        include_str!("../../shaders/shared/record.wgsl"),
    ),
    (
        "shared/flow_mcf.wgsl",
        include_str!("../../shaders/shared/flow_mcf.wgsl"),
    ),
    (
        "shared/flow_forced.wgsl",
        include_str!("../../shaders/shared/flow_forced.wgsl"),
    ),
    (
        "shared/mat3.wgsl",
        include_str!("../../shaders/shared/mat3.wgsl"),
    ),
    (
        "shared/nodes_buffer.wgsl",
        include_str!("../../shaders/shared/nodes_buffer.wgsl"),
    ),
    (
        "shared/nodes_texture.wgsl",
        include_str!("../../shaders/shared/nodes_texture.wgsl"),
    ),
];

/// The include directive: a line `//!include shared/<name>.wgsl` is replaced by that
/// file (each file at most once per kernel, nested includes resolved the same way).
pub const INCLUDE: &str = "//!include ";

/// WGSL put together from several files, with the origin of every line.
#[derive(Clone, Debug)]
pub struct Assembled {
    pub text: String,
    /// For line `i` (0-based) of `text`: the file (`shaders/...`, or the preamble) and its
    /// 1-based line number there.
    pub lines: Vec<(String, usize)>,
}

impl Assembled {
    /// Resolves the include directives of `text` (the file `shaders/<file>`) with
    /// `resolve` (the name an include gives, relative to `shaders/` -> the file it stands
    /// for, relative to `shaders/`, and its text).
    pub fn new(
        file: &str,
        text: &str,
        resolve: &dyn Fn(&str) -> Option<(&'static str, &'static str)>,
    ) -> Result<Assembled, String> {
        let mut a = Assembled {
            text: String::new(),
            lines: Vec::new(),
        };
        let mut seen = Vec::new();
        a.push_file(file, text, resolve, &mut seen)?;
        Ok(a)
    }

    fn push_file(
        &mut self,
        file: &str,
        text: &str,
        resolve: &dyn Fn(&str) -> Option<(&'static str, &'static str)>,
        seen: &mut Vec<String>,
    ) -> Result<(), String> {
        for (i, line) in text.lines().enumerate() {
            if let Some(name) = line.trim().strip_prefix(INCLUDE) {
                let name = name.trim();
                if seen.iter().any(|s| s == name) {
                    continue;
                }
                seen.push(name.to_string());
                let (path, inner) = resolve(name).ok_or_else(|| {
                    format!("{file}:{}: no shared WGSL file `{name}` to include", i + 1)
                })?;
                self.push_file(&format!("shaders/{path}"), inner, resolve, seen)?;
                continue;
            }
            self.push_line(file, i + 1, line);
        }
        Ok(())
    }

    fn push_line(&mut self, file: &str, line: usize, text: &str) {
        self.text.push_str(text);
        self.text.push('\n');
        self.lines.push((file.to_string(), line));
    }

    /// Appends generated text (the preamble) under the name `origin`.
    pub fn push_generated(&mut self, origin: &str, text: &str) {
        for (i, line) in text.lines().enumerate() {
            self.push_line(origin, i + 1, line);
        }
    }

    /// Puts generated lines before everything else (directives such as `enable`, which
    /// WGSL wants first); `origin` names them in messages.
    pub fn push_front_generated(&mut self, origin: &str, text: &str) {
        let mut front = Assembled {
            text: String::new(),
            lines: Vec::new(),
        };
        front.push_generated(origin, text);
        front.text.push_str(&self.text);
        front.lines.append(&mut self.lines);
        *self = front;
    }

    /// `file:line:column` of the 1-based `line` and `column` of the assembled text.
    pub fn origin(&self, line: usize, column: usize) -> String {
        match self.lines.get(line.wrapping_sub(1)) {
            Some((file, l)) => format!("{file}:{l}:{column}"),
            None => format!("<assembled>:{line}:{column}"),
        }
    }

    /// Parses and validates the text with naga; an error message names the original
    /// file and line of every place naga points at. `what` names the kernel and variant.
    pub fn validate(
        &self,
        what: &str,
        caps: naga::valid::Capabilities,
    ) -> Result<naga::Module, String> {
        use naga::valid::{ValidationFlags, Validator};
        let module = naga::front::wgsl::parse_str(&self.text)
            .map_err(|e| self.message(what, &e.emit_to_string_with_path(&self.text, TAG)))?;
        Validator::new(ValidationFlags::all(), caps)
            .validate(&module)
            .map_err(|e| self.message(what, &e.emit_to_string_with_path(&self.text, TAG)))?;
        Ok(module)
    }

    /// naga's message with every `TAG:line:column` replaced by the original place (the
    /// numbers in naga's source excerpt stay those of the assembled text).
    fn message(&self, what: &str, naga: &str) -> String {
        let mut out = String::new();
        let mut first = None;
        let mut rest = naga;
        while let Some(at) = rest.find(TAG) {
            out.push_str(&rest[..at]);
            let after = &rest[at + TAG.len()..];
            let (place, len) = parse_place(after).unwrap_or((None, 0));
            match place {
                Some((line, column)) => {
                    let o = self.origin(line, column);
                    first.get_or_insert_with(|| o.clone());
                    out.push_str(&o);
                }
                None => out.push_str(TAG),
            }
            rest = &after[len..];
        }
        out.push_str(rest);
        let head = first.unwrap_or_else(|| "<assembled>".into());
        format!("{head}: in {what}:\n{out}")
    }
}

/// The path naga is given for the assembled text (replaced in its messages).
const TAG: &str = "<bgn-assembled-wgsl>";

/// `:line:column` at the start of `s`: the two numbers and the length parsed.
fn parse_place(s: &str) -> Option<(Option<(usize, usize)>, usize)> {
    let number = |t: &str| -> Option<(usize, usize)> {
        let digits = t.bytes().take_while(u8::is_ascii_digit).count();
        Some((t.get(..digits)?.parse().ok()?, digits))
    };
    let rest = s.strip_prefix(':')?;
    let (line, n1) = number(rest)?;
    let rest = rest[n1..].strip_prefix(':')?;
    let (column, n2) = number(rest)?;
    Some((Some((line, column)), 1 + n1 + 1 + n2))
}

fn shared(name: &str) -> Option<&'static str> {
    SHARED.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// The include that stands for the variant's position representation.
pub const POSITION_INCLUDE: &str = "shared/position.wgsl";

/// The shared file behind [`POSITION_INCLUDE`] for `positions`.
/// What `//!include shared/flow.wgsl` stands for in `kernel`: the node entries with the
/// forcing term in the forced kernels, those of mean curvature flow elsewhere.
pub fn flow_file(kernel: Kernel) -> &'static str {
    if kernel.forced() {
        "shared/flow_forced.wgsl"
    } else {
        "shared/flow_mcf.wgsl"
    }
}

/// The include that [`flow_file`] resolves.
pub const FLOW_INCLUDE: &str = "shared/flow.wgsl";

pub fn position_file(positions: Positions) -> &'static str {
    match positions {
        Positions::F32 | Positions::F64 => "shared/position_float.wgsl",
        Positions::Fixed => "shared/position_fixed.wgsl",
    }
}

/// The include that stands for the node storage of the step kernels.
pub const NODES_INCLUDE: &str = "shared/nodes.wgsl";

/// What [`NODES_INCLUDE`] stands for in `kernel` built with `storage` in `variant`.
pub fn nodes_file(kernel: Kernel, variant: Variant, storage: NodeStorage) -> &'static str {
    if kernel.texel_format("x", variant, storage).is_some() {
        "shared/nodes_texture.wgsl"
    } else {
        "shared/nodes_buffer.wgsl"
    }
}

/// The conversions between a position and its texel in the node textures (generated:
/// they name the position type), and the texture's row width.
fn texel_functions(variant: Variant) -> String {
    let (texel, of_texel, to_texel) = match variant.positions {
        Positions::F32 => (
            "vec4<f32>",
            "return t.xy;",
            "return vec4<f32>(p, 0.0, 0.0);",
        ),
        // The two words of each f64, low first: the bytes of the f64 buffer element.
        Positions::F64 => (
            "vec4<u32>",
            "return vec2<f64>(bitcast<f64>(u64(t.x) | (u64(t.y) << 32u)), \
             bitcast<f64>(u64(t.z) | (u64(t.w) << 32u)));",
            "let a = bitcast<u64>(p.x);\n    let b = bitcast<u64>(p.y);\n    \
             return vec4<u32>(u32(a & 0xfffffffflu), u32(a >> 32u), u32(b & 0xfffffffflu), u32(b >> 32u));",
        ),
        Positions::Fixed => ("vec4<u32>", "return t;", "return p;"),
    };
    format!(
        "const NODE_TEXTURE_SHIFT: u32 = {NODE_TEXTURE_SHIFT}u;
const NODE_TEXTURE_MASK: u32 = {}u;
fn pos2_of_texel(t: {texel}) -> pos2 {{
    {of_texel}
}}
fn texel_of_pos2(p: pos2) -> {texel} {{
    {to_texel}
}}
",
        NODE_TEXTURE_WIDTH - 1
    )
}

/// The kernel file with its includes resolved, then its binding declarations and the
/// preamble of `variant`, with storage buffers.
pub fn assembled(kernel: Kernel, variant: Variant) -> Assembled {
    assembled_with(kernel, variant, NodeStorage::Buffers)
}

/// [`assembled`] with the node storage `storage` (which changes only the step kernels
/// with f32 arithmetic).
pub fn assembled_with(kernel: Kernel, variant: Variant, storage: NodeStorage) -> Assembled {
    let resolve = |name: &str| {
        let path = if name == POSITION_INCLUDE {
            position_file(variant.positions)
        } else if name == FLOW_INCLUDE {
            flow_file(kernel)
        } else if name == NODES_INCLUDE {
            nodes_file(kernel, variant, storage)
        } else {
            SHARED.iter().find(|(n, _)| *n == name)?.0
        };
        Some((path, shared(path)?))
    };
    let mut a =
        Assembled::new(kernel.file(), kernel.text(), &resolve).unwrap_or_else(|e| panic!("{e}"));
    a.push_generated(
        &format!("<bindings of {}, src/kernels/wgsl.rs>", kernel.name()),
        &bindings_wgsl(kernel, variant, storage),
    );
    a.push_generated(
        &format!("<preamble {variant}, src/kernels/wgsl.rs>"),
        &preamble(variant),
    );
    if nodes_file(kernel, variant, storage) == "shared/nodes_texture.wgsl" {
        a.push_generated(
            &format!("<node texels {variant}, src/kernels/wgsl.rs>"),
            &texel_functions(variant),
        );
    }
    if variant.needs_f64() {
        // naga 31 (wgpu 31) accepts f64 only behind this directive; wgpu enables it where
        // the device has `SHADER_F64`.
        a.push_front_generated(
            &format!("<directives {variant}, src/kernels/wgsl.rs>"),
            "enable wgpu_f64;",
        );
    }
    a
}

/// The full WGSL of `kernel` in `variant`: the file with its includes, its bindings, then
/// the preamble.
pub fn source(kernel: Kernel, variant: Variant) -> String {
    assembled(kernel, variant).text
}

/// [`source`] with the node storage `storage`.
pub fn source_with(kernel: Kernel, variant: Variant, storage: NodeStorage) -> String {
    assembled_with(kernel, variant, storage).text
}

/// The naga capabilities `variant` needs.
fn capabilities(variant: Variant) -> naga::valid::Capabilities {
    use naga::valid::Capabilities;
    if variant.needs_f64() {
        Capabilities::FLOAT64 | Capabilities::SHADER_INT64
    } else {
        Capabilities::empty()
    }
}

/// Parses and validates one kernel with naga; the error names the file and line (in the
/// kernel or in the shared file it includes).
pub fn validate(kernel: Kernel, variant: Variant) -> Result<naga::Module, String> {
    validate_with(kernel, variant, NodeStorage::Buffers)
}

/// [`validate`] with the node storage `storage`.
pub fn validate_with(
    kernel: Kernel,
    variant: Variant,
    storage: NodeStorage,
) -> Result<naga::Module, String> {
    let what = match storage {
        NodeStorage::Buffers => format!("{} ({variant})", kernel.file()),
        NodeStorage::Textures => format!("{} ({variant}, node textures)", kernel.file()),
    };
    assembled_with(kernel, variant, storage).validate(&what, capabilities(variant))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kernel_validates_in_both_precisions() {
        let mut failures = Vec::new();
        for k in Kernel::ALL {
            for v in Variant::ALL {
                for storage in NodeStorage::ALL {
                    if let Err(e) = validate_with(k, v, storage) {
                        failures.push(e);
                    }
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
        // No kernel or shared file names a precision: one source for both.
        let files = Kernel::ALL
            .iter()
            .map(|k| (k.file().to_string(), k.text()))
            .chain(SHARED.iter().map(|(n, t)| (format!("shaders/{n}"), *t)));
        for (file, text) in files {
            for (i, line) in text.lines().enumerate() {
                let code = line.split("//").next().unwrap_or("");
                assert!(
                    !code.contains("f32") && !code.contains("f64"),
                    "{file}:{} names a precision",
                    i + 1
                );
            }
        }
    }

    /// Every line of an assembled kernel maps back to the line of its file, and every
    /// shared file is included at most once.
    #[test]
    fn line_map_points_into_the_original_files() {
        for k in Kernel::ALL {
            let a = assembled(k, Variant::F64);
            let lines: Vec<&str> = a.text.lines().collect();
            assert_eq!(lines.len(), a.lines.len());
            for (line, (file, l)) in lines.iter().zip(&a.lines) {
                let original = if file == k.file() {
                    k.text()
                } else if let Some(name) = file.strip_prefix("shaders/") {
                    shared(name).unwrap_or_else(|| panic!("{file}"))
                } else {
                    continue; // the preamble
                };
                assert_eq!(original.lines().nth(l - 1), Some(*line), "{file}:{l}");
            }
            for (name, _) in SHARED {
                let starts = a
                    .lines
                    .iter()
                    .filter(|(f, l)| *l == 1 && *f == format!("shaders/{name}"))
                    .count();
                assert!(starts <= 1, "{}: {name} included {starts} times", k.file());
            }
            assert!(!a.text.contains(INCLUDE), "{}: include left", k.file());
        }
    }

    /// Resolves the test's own shared files.
    fn test_files(name: &str) -> Option<(&'static str, &'static str)> {
        let text = match name {
            "shared/good.wgsl" => "fn good() -> real {\n    return real(1.0);\n}\n",
            "shared/broken.wgsl" => "// a comment\nfn broken() -> real {\n    return 1.0 +;\n}\n",
            "shared/bad_type.wgsl" => "\nfn bad() -> real {\n    return vec2<u32>(1u);\n}\n",
            _ => return None,
        };
        let path = [
            "shared/good.wgsl",
            "shared/broken.wgsl",
            "shared/bad_type.wgsl",
        ]
        .into_iter()
        .find(|p| *p == name)?;
        Some((path, text))
    }

    fn check(file: &str, text: &str) -> String {
        let mut a = Assembled::new(file, text, &test_files).unwrap();
        a.push_generated("<preamble>", &preamble(Variant::F32));
        a.validate(file, capabilities(Variant::F32)).unwrap_err()
    }

    #[test]
    fn broken_shader_error_names_file_and_line() {
        let err = check(
            "shaders/broken.wgsl",
            "//!include shared/good.wgsl\nfn f() -> real { return 1.0 +; }\n",
        );
        assert!(err.contains("shaders/broken.wgsl:2:"), "{err}");
        assert!(!err.contains(TAG), "{err}");
    }

    #[test]
    fn error_in_a_shared_file_names_that_file_and_line() {
        // A parse error, after a first include that shifts the assembled lines.
        let err = check(
            "shaders/kernel.wgsl",
            "//!include shared/good.wgsl\n\n//!include shared/broken.wgsl\nfn f() {}\n",
        );
        assert!(err.contains("shaders/shared/broken.wgsl:3:"), "{err}");
        // A validation (type) error.
        let err = check(
            "shaders/kernel.wgsl",
            "//!include shared/good.wgsl\n//!include shared/bad_type.wgsl\n",
        );
        // naga 31 points at the returned expression, line 3 of the shared file, column 12.
        assert!(err.contains("shaders/shared/bad_type.wgsl:3:12:"), "{err}");
        // A missing file.
        let e = Assembled::new(
            "shaders/k.wgsl",
            "\n//!include shared/none.wgsl\n",
            &test_files,
        )
        .unwrap_err();
        assert!(
            e.contains("shaders/k.wgsl:2:") && e.contains("shared/none.wgsl"),
            "{e}"
        );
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
            let v = Variant::new(p, Positions::plain(p)).unwrap();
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
                                (
                                    "stride".into(),
                                    std::mem::offset_of!(GpuCurve, stride) as u32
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
