//! Every WGSL kernel parses, validates, specialises its overrides and lowers
//! to SPIR-V with naga, and the generated metadata matches naga's reflection.
//! The source checked is the crate's embedded one, includes expanded, which is
//! what the GPU backend compiles. Needs no GPU.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use naga::valid::{Capabilities, ValidationFlags, Validator};
use surrogate_shaders::{BindingKind, KERNELS};

#[path = "../build/include.rs"]
mod include;

fn wgsl_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("wgsl")
}

fn read_include(name: &str) -> Result<String, String> {
    std::fs::read_to_string(wgsl_dir().join(include::INCLUDE_DIR).join(name)).map_err(|e| e.to_string())
}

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

#[test]
fn embedded_sources_are_the_expanded_files() {
    for k in KERNELS {
        let raw = std::fs::read_to_string(wgsl_dir().join(k.file)).expect("kernel file");
        let expanded = include::expand(k.file, &raw, &mut read_include).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(k.wgsl, expanded, "{}: stale or differently expanded", k.file);
        assert!(k.wgsl.lines().all(|l| include::directive(l).is_none()), "{}: directive left", k.file);
    }
}

/// Module-scope `fn`, `const` and `struct` declarations of `src`, each as its
/// text up to the closing `}` at column 0 (one line for a `const`).
fn declarations(src: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut lines = src.lines();
    while let Some(line) = lines.next() {
        if line.starts_with("const ") {
            out.insert(line.to_string());
        } else if line.starts_with("fn ") || line.starts_with("struct ") {
            let mut item = line.to_string();
            for l in lines.by_ref() {
                item.push('\n');
                item.push_str(l);
                if l == "}" {
                    break;
                }
            }
            out.insert(item);
        }
    }
    out
}

#[test]
fn no_kernel_keeps_its_own_copy_of_a_shared_helper() {
    let mut shared = BTreeSet::new();
    for e in std::fs::read_dir(wgsl_dir().join(include::INCLUDE_DIR)).expect("include dir") {
        let path = e.expect("entry").path();
        shared.extend(declarations(&std::fs::read_to_string(&path).expect("include file")));
    }
    assert!(shared.iter().any(|d| d.starts_with("fn finite_bits(")));
    for k in KERNELS {
        let raw = std::fs::read_to_string(wgsl_dir().join(k.file)).expect("kernel file");
        let copies: Vec<_> = declarations(&raw).intersection(&shared).cloned().collect();
        assert!(copies.is_empty(), "{}: copies of what wgsl/include/ holds: {copies:?}", k.file);
    }
}

#[test]
fn include_step_errors_name_the_problem() {
    let files = [
        ("a.wgsl", "// #include \"b.wgsl\"\nfn a() {}\n"),
        ("b.wgsl", "// #include \"a.wgsl\"\n"),
        ("c.wgsl", "fn c() {}\n"),
        ("d.wgsl", "// #include \"c.wgsl\"\nfn d() { c(); }\n"),
    ];
    let mut read = |name: &str| {
        files.iter().find(|(n, _)| *n == name).map(|(_, t)| t.to_string()).ok_or_else(|| "not found".to_string())
    };

    let missing = include::expand("k.wgsl", "\n// #include \"nope.wgsl\"\n", &mut read)
        .expect_err("a missing include is an error");
    assert_eq!(missing, "k.wgsl:2: include \"nope.wgsl\": not found");

    let cycle = include::expand("k.wgsl", "// #include \"a.wgsl\"\n", &mut read).expect_err("a cycle is an error");
    assert_eq!(cycle, "include/b.wgsl:1: include cycle: k.wgsl -> include/a.wgsl -> include/b.wgsl -> include/a.wgsl");

    let malformed =
        include::expand("k.wgsl", "// #include <c.wgsl>\n", &mut read).expect_err("a malformed directive is an error");
    assert!(malformed.starts_with("k.wgsl:1: malformed include"), "{malformed}");
    let nested = include::expand("k.wgsl", "// #include \"../c.wgsl\"\n", &mut read)
        .expect_err("a path in the name is an error");
    assert!(nested.starts_with("k.wgsl:1: malformed include"), "{nested}");

    // Once per kernel: d's include of c is satisfied by the kernel's.
    let once = include::expand("k.wgsl", "// #include \"c.wgsl\"\n// #include \"d.wgsl\"\n", &mut read)
        .expect("a repeated include is fine");
    assert_eq!(once.matches("fn c()").count(), 1, "{once}");
    assert!(once.contains("// >>> include/d.wgsl\n// include/c.wgsl is already included above\nfn d()"), "{once}");
}
