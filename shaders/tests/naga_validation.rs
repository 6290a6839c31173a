//! Every WGSL kernel parses, validates, specialises its overrides and lowers
//! to SPIR-V with naga, and the generated metadata matches naga's reflection.
//! Needs no GPU.

use std::collections::BTreeSet;

use naga::valid::{Capabilities, ValidationFlags, Validator};
use surrogate_shaders::{BindingKind, KERNELS};

fn validate(module: &naga::Module) -> naga::valid::ModuleInfo {
    Validator::new(ValidationFlags::all(), Capabilities::default()).validate(module).unwrap_or_else(|e| panic!("{e:?}"))
}

#[test]
fn every_wgsl_file_is_an_exported_kernel() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("wgsl");
    let on_disk: BTreeSet<String> = std::fs::read_dir(&dir)
        .expect("wgsl dir")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".wgsl"))
        .collect();
    let exported: BTreeSet<String> = KERNELS.iter().map(|k| k.file.to_string()).collect();
    assert_eq!(on_disk, exported);
    let expected: BTreeSet<String> = [
        "icp_reduce",
        "nn_brute",
        "nn_grid",
        "normals",
        "ransac_circles",
        "ransac_planes",
        "stride",
        "unproject",
        "voxel_keys",
    ]
    .iter()
    .map(|n| format!("{n}.wgsl"))
    .collect();
    assert_eq!(exported, expected);
}

#[test]
fn every_kernel_validates_and_matches_its_metadata() {
    for k in KERNELS {
        let module =
            naga::front::wgsl::parse_str(k.wgsl).unwrap_or_else(|e| panic!("{}: {}", k.file, e.emit_to_string(k.wgsl)));
        let info = validate(&module);

        // Bindings as naga sees them.
        let mut reflected: Vec<(u32, u32, String, BindingKind)> = module
            .global_variables
            .iter()
            .filter_map(|(_, g)| {
                let b = g.binding.as_ref()?;
                let kind = match g.space {
                    naga::AddressSpace::Uniform => BindingKind::Uniform,
                    naga::AddressSpace::Storage { access } if access.contains(naga::StorageAccess::STORE) => {
                        BindingKind::StorageReadWrite
                    }
                    naga::AddressSpace::Storage { .. } => BindingKind::StorageRead,
                    other => panic!("{}: unexpected address space {other:?}", k.file),
                };
                Some((b.group, b.binding, g.name.clone().unwrap_or_default(), kind))
            })
            .collect();
        reflected.sort_by_key(|r| (r.0, r.1));
        let declared: Vec<(u32, u32, String, BindingKind)> =
            k.bindings.iter().map(|b| (b.group, b.binding, b.name.to_string(), b.kind)).collect();
        assert_eq!(reflected, declared, "{}: bindings", k.file);
        assert!(k.storage_buffers() <= 4, "{}: more than the downlevel 4 storage buffers", k.file);

        // Exactly one compute entry point, as declared.
        assert_eq!(module.entry_points.len(), 1, "{}", k.file);
        let ep = &module.entry_points[0];
        assert_eq!(ep.stage, naga::ShaderStage::Compute, "{}", k.file);
        assert_eq!(ep.name, k.entry_point, "{}", k.file);

        // Specialise the overrides the way the backend does, then check the
        // resolved workgroup size and that SPIR-V (Vulkan) generation works.
        let mut constants = naga::back::PipelineConstants::default();
        if let Some(name) = k.workgroup_size_override {
            constants.insert(name.to_string(), f64::from(k.workgroup_size[0]));
        }
        let (resolved, resolved_info) = naga::back::pipeline_constants::process_overrides(
            &module,
            &info,
            Some((naga::ShaderStage::Compute, k.entry_point)),
            &constants,
        )
        .unwrap_or_else(|e| panic!("{}: {e:?}", k.file));
        assert_eq!(resolved.entry_points[0].workgroup_size, k.workgroup_size, "{}", k.file);
        let invocations: u32 = k.workgroup_size.iter().product();
        assert!(invocations <= 256, "{}: over the default 256 invocations", k.file);
        let spv = naga::back::spv::write_vec(&resolved, &resolved_info, &naga::back::spv::Options::default(), None)
            .unwrap_or_else(|e| panic!("{}: {e:?}", k.file));
        assert!(!spv.is_empty());
    }
}

#[test]
fn host_visible_constants_are_exported() {
    use surrogate_shaders::{ICP_REDUCE, RANSAC_CIRCLES, RANSAC_PLANES};
    assert_eq!(ICP_REDUCE.constant("N_SUMS"), Some(44));
    for k in [RANSAC_PLANES, RANSAC_CIRCLES] {
        assert!(k.constant("HB").is_some() && k.constant("PPT").is_some(), "{}", k.file);
    }
}
