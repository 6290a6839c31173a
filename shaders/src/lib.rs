//! Surrogate's WGSL compute kernels, embedded with their metadata.
//!
//! `build.rs` reads every file in `wgsl/` and generates one [`Kernel`] const
//! per file: source, entry point, workgroup size (and the `override` that sets
//! it), bindings and `u32` consts. The wgpu backend in `surrogate-compute`
//! creates its bind group layouts and pipelines from this table, so nothing
//! about a kernel's interface is written twice. Each kernel has a CPU twin in
//! `surrogate_compute::cpu` that computes the same values.

/// How a binding is declared in WGSL.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BindingKind {
    /// `var<uniform>`.
    Uniform,
    /// `var<storage, read>`.
    StorageRead,
    /// `var<storage, read_write>`.
    StorageReadWrite,
}

/// One resource binding of a kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Binding {
    pub group: u32,
    pub binding: u32,
    /// The WGSL variable name, for labels and errors.
    pub name: &'static str,
    pub kind: BindingKind,
}

/// A compute kernel: one WGSL file with one entry point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Kernel {
    /// File stem, e.g. `"unproject"`.
    pub name: &'static str,
    /// File name inside `wgsl/`.
    pub file: &'static str,
    pub wgsl: &'static str,
    pub entry_point: &'static str,
    /// The default workgroup size.
    pub workgroup_size: [u32; 3],
    /// The `override` that sets `workgroup_size[0]`, if the size is overridable.
    pub workgroup_size_override: Option<&'static str>,
    /// Sorted by (group, binding).
    pub bindings: &'static [Binding],
    /// Module-scope `const NAME: u32` values the host's dispatch math needs.
    pub constants: &'static [(&'static str, u32)],
}

impl Kernel {
    /// A module-scope `u32` const of the kernel, e.g. hypotheses per workgroup.
    pub fn constant(&self, name: &str) -> Option<u32> {
        self.constants.iter().find(|(n, _)| *n == name).map(|(_, v)| *v)
    }

    /// Number of storage buffers (the downlevel limit is 4 per stage).
    pub fn storage_buffers(&self) -> usize {
        self.bindings.iter().filter(|b| b.kind != BindingKind::Uniform).count()
    }
}

include!(concat!(env!("OUT_DIR"), "/kernels.rs"));
