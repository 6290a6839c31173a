//! Uniform blocks, field for field the `Params` struct of each WGSL kernel
//! (sizes are multiples of 16 so they satisfy uniform layout rules).

use bytemuck::{Pod, Zeroable};

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub(crate) struct Unproject {
    pub width: u32,
    pub base: u32,
    pub count: u32,
    pub use_mask: u32,
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub(crate) struct Stride {
    pub row_step: u32,
    pub out_width: u32,
    pub factor: u32,
    pub count: u32,
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub(crate) struct VoxelKeys {
    pub count: u32,
    pub inv_leaf: f32,
    pub _pad: [u32; 2],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub(crate) struct Normals {
    pub width: u32,
    pub band_height: u32,
    pub out_row0: u32,
    pub count: u32,
    pub radius: i32,
    pub min_neighbors: u32,
    pub max_d2: f32,
    pub _pad: u32,
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub(crate) struct IcpReduce {
    pub pose: [[f32; 4]; 3],
    pub centre: [f32; 4],
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    pub width: u32,
    pub height: u32,
    pub n_source: u32,
    pub method: u32,
    pub association: u32,
    pub max_d2: f32,
    pub _pad: [u32; 2],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub(crate) struct NnBrute {
    pub pose: [[f32; 4]; 3],
    pub n_source: u32,
    pub n_target: u32,
    pub _pad: [u32; 2],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub(crate) struct NnGrid {
    pub pose: [[f32; 4]; 3],
    pub origin_cell: [f32; 4],
    pub nx: u32,
    pub ny: u32,
    pub nz: u32,
    pub n_source: u32,
    pub radius: f32,
    pub max_d2: f32,
    pub pad: f32,
    pub _pad: u32,
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub(crate) struct Score {
    pub n_points: u32,
    pub n_hyps: u32,
    pub threshold: f32,
    pub _pad: u32,
}

#[cfg(test)]
mod tests {
    // Sizes of the WGSL structs (naga's layout), checked here without a GPU.
    #[test]
    fn sizes_match_wgsl() {
        use std::mem::size_of;
        assert_eq!(size_of::<super::Unproject>(), 32);
        assert_eq!(size_of::<super::Stride>(), 16);
        assert_eq!(size_of::<super::VoxelKeys>(), 16);
        assert_eq!(size_of::<super::Normals>(), 32);
        assert_eq!(size_of::<super::IcpReduce>(), 112);
        assert_eq!(size_of::<super::NnBrute>(), 64);
        assert_eq!(size_of::<super::NnGrid>(), 96);
        assert_eq!(size_of::<super::Score>(), 16);
    }
}
