//! Bad input matrix: every malformed request gets INVALID_ARGUMENT whose
//! message (and google.rpc.BadRequest detail) names the field, and after each
//! one a good call still succeeds: the server survived.

use bytes::Bytes;
use surrogate_compute::{BackendChoice, CloudPoint, Intrinsics};
use surrogate_proto::convert;
use surrogate_proto::v1::downsample_request::Method;
use surrogate_proto::v1::perception_service_client::PerceptionServiceClient;
use surrogate_proto::v1::{
    DownsampleRequest, FitPlanesRequest, IcpAssociation, IcpMethod, Image, PointCloud2, PointFieldDatatype, Quaternion,
    RegisterCloudsRequest, Stride, Transform, UnprojectDepthRequest, VoxelGrid,
};
use surrogate_tests::{TestServer, load_cloud, request};
use tonic::transport::Channel;
use tonic_types::StatusExt as _;

/// One bad request and the field path its error must name.
enum Bad {
    Downsample(DownsampleRequest),
    FitPlanes(FitPlanesRequest),
    Register(Box<RegisterCloudsRequest>),
    Unproject(UnprojectDepthRequest),
}

struct Case {
    name: &'static str,
    request: Bad,
    field: &'static str,
    /// Extra text the message must contain (e.g. the point index).
    contains: &'static str,
}

fn set_point(msg: &PointCloud2, i: usize, p: CloudPoint) -> PointCloud2 {
    let mut data = msg.data.to_vec();
    let at = i * msg.point_step as usize;
    for (k, c) in p.iter().enumerate() {
        data[at + 4 * k..at + 4 * k + 4].copy_from_slice(&c.to_le_bytes());
    }
    PointCloud2 { data: Bytes::from(data), ..msg.clone() }
}

fn voxel(cloud: PointCloud2, leaf: f32) -> Bad {
    Bad::Downsample(DownsampleRequest {
        cloud: Some(cloud),
        method: Some(Method::VoxelGrid(VoxelGrid { leaf_size_m: leaf })),
    })
}

fn planes(cloud: PointCloud2, hypotheses: u32) -> FitPlanesRequest {
    FitPlanesRequest { cloud: Some(cloud), distance_threshold_m: 0.01, hypotheses, ..Default::default() }
}

fn depth_image() -> Image {
    Image {
        height: 3,
        width: 4,
        encoding: "16UC1".into(),
        step: 8,
        data: Bytes::from(vec![0xe8; 24]),
        ..Default::default()
    }
}

fn small_k() -> Intrinsics {
    Intrinsics { width: 4, height: 3, fx: 2.0, fy: 2.0, cx: 1.5, cy: 1.0 }
}

fn cases() -> anyhow::Result<Vec<Case>> {
    let bun = load_cloud("bun4.pcd")?.msg();
    let src = load_cloud("bun0.pcd")?.msg();
    let register = |f: &dyn Fn(&mut RegisterCloudsRequest)| {
        let mut r =
            RegisterCloudsRequest { source: Some(src.clone()), target: Some(bun.clone()), ..Default::default() };
        f(&mut r);
        Bad::Register(Box::new(r))
    };
    let mut truncated = bun.clone();
    truncated.data = truncated.data.slice(..truncated.data.len() - 1);
    let mut empty_data = bun.clone();
    empty_data.data = Bytes::new();
    let mut no_points = bun.clone();
    no_points.width = 0;
    no_points.row_step = 0;
    no_points.data = Bytes::new();
    let mut short_step = bun.clone();
    short_step.point_step = 8;
    short_step.row_step = 8 * short_step.width;
    short_step.data = short_step.data.slice(..short_step.row_step as usize);
    let mut no_z = bun.clone();
    no_z.fields.retain(|f| f.name != "z");
    let mut int_z = bun.clone();
    int_z.fields[2].datatype = PointFieldDatatype::Int32 as i32;
    let mut unset_type = bun.clone();
    unset_type.fields[0].datatype = PointFieldDatatype::Unspecified as i32;
    let mut short_row = bun.clone();
    short_row.row_step -= 1;

    let mut uncalibrated = convert::encode_intrinsics(&small_k(), "cam");
    uncalibrated.k[0] = 0.0;
    let mut distorted = convert::encode_intrinsics(&small_k(), "cam");
    distorted.d[0] = 0.2;
    let organised_target = convert::encode_points(4, 3, &[[0.0, 0.0, 1.0]; 12], "cam", None);

    let c = |name, request, field, contains| Case { name, request, field, contains };
    Ok(vec![
        c("partial NaN", voxel(set_point(&bun, 5, [f32::NAN, 0.1, 0.1]), 0.02), "cloud.data", "point 5"),
        c("Inf", voxel(set_point(&bun, 7, [0.1, f32::INFINITY, 0.1]), 0.02), "cloud.data", "point 7"),
        c("-Inf", voxel(set_point(&bun, 9, [0.1, 0.1, f32::NEG_INFINITY]), 0.02), "cloud.data", "point 9"),
        c("huge coordinate", voxel(set_point(&bun, 3, [1e6, 0.0, 0.0]), 0.02), "cloud.data", "point 3"),
        c("empty cloud data", voxel(empty_data, 0.02), "cloud.data", "0 bytes"),
        c("no points", voxel(no_points, 0.02), "cloud.width", "empty"),
        c("data length mismatch", voxel(truncated, 0.02), "cloud.data", "expected"),
        c("point_step smaller than fields", voxel(short_step, 0.02), "cloud.point_step", "`z`"),
        c("row_step too small", voxel(short_row, 0.02), "cloud.row_step", ""),
        c("missing z field", voxel(no_z, 0.02), "cloud.fields", "`z`"),
        c("z is INT32", voxel(int_z, 0.02), "cloud.fields[2].datatype", "INT32"),
        c("x datatype unset", voxel(unset_type, 0.02), "cloud.fields[0].datatype", ""),
        c(
            "missing cloud",
            Bad::Downsample(DownsampleRequest { cloud: None, method: Some(Method::Stride(Stride { factor: 2 })) }),
            "cloud",
            "required",
        ),
        c("no method", Bad::Downsample(DownsampleRequest { cloud: Some(bun.clone()), method: None }), "method", ""),
        c("leaf 0", voxel(bun.clone(), 0.0), "voxel_grid.leaf_size_m", ""),
        c("leaf negative", voxel(bun.clone(), -0.02), "voxel_grid.leaf_size_m", ""),
        c("leaf NaN", voxel(bun.clone(), f32::NAN), "voxel_grid.leaf_size_m", ""),
        c("leaf 1e9", voxel(bun.clone(), 1e9), "voxel_grid.leaf_size_m", ""),
        c(
            "stride 0",
            Bad::Downsample(DownsampleRequest {
                cloud: Some(bun.clone()),
                method: Some(Method::Stride(Stride { factor: 0 })),
            }),
            "stride.factor",
            "",
        ),
        c("hypotheses 0", Bad::FitPlanes(planes(bun.clone(), 0)), "hypotheses", ""),
        c("hypotheses 1e9", Bad::FitPlanes(planes(bun.clone(), 1_000_000_000)), "hypotheses", ""),
        c(
            "max_planes 65",
            Bad::FitPlanes(FitPlanesRequest { max_planes: 65, ..planes(bun.clone(), 10) }),
            "max_planes",
            "",
        ),
        c(
            "negative threshold",
            Bad::FitPlanes(FitPlanesRequest { distance_threshold_m: -0.01, ..planes(bun.clone(), 10) }),
            "distance_threshold_m",
            "",
        ),
        c("max_iterations 1e6", register(&|r| r.max_iterations = 1_000_000), "max_iterations", ""),
        c(
            "negative correspondence distance",
            register(&|r| r.max_correspondence_distance_m = -0.05),
            "max_correspondence_distance_m",
            "",
        ),
        c(
            "non-unit quaternion",
            register(&|r| {
                r.initial_target_from_source =
                    Some(Transform { translation: None, rotation: Some(Quaternion { x: 0.0, y: 0.0, z: 0.5, w: 1.0 }) })
            }),
            "initial_target_from_source.rotation",
            "norm",
        ),
        c(
            "projective without camera info",
            register(&|r| r.association = IcpAssociation::Projective as i32),
            "target_camera_info",
            "PROJECTIVE",
        ),
        c(
            "projective with fx = 0",
            register(&|r| {
                r.association = IcpAssociation::Projective as i32;
                r.target_camera_info = Some(uncalibrated.clone());
            }),
            "target_camera_info.k",
            "uncalibrated",
        ),
        c(
            "projective onto an unorganised target",
            register(&|r| {
                r.association = IcpAssociation::Projective as i32;
                r.target_camera_info = Some(convert::encode_intrinsics(&small_k(), "cam"));
            }),
            "target",
            "organised",
        ),
        c(
            "point-to-plane, source with partial NaN",
            register(&|r| {
                r.method = IcpMethod::PointToPlane as i32;
                r.source = Some(set_point(&src, 11, [0.0, f32::NAN, 0.0]));
            }),
            "source.data",
            "point 11",
        ),
        c("unknown method enum", register(&|r| r.method = 99), "method", "99"),
        c("missing target", register(&|r| r.target = None), "target", "required"),
        c(
            "camera info fx = 0",
            Bad::Unproject(UnprojectDepthRequest {
                depth: Some(depth_image()),
                camera_info: Some(uncalibrated.clone()),
            }),
            "camera_info.k",
            "uncalibrated",
        ),
        c(
            "distorted camera",
            Bad::Unproject(UnprojectDepthRequest { depth: Some(depth_image()), camera_info: Some(distorted.clone()) }),
            "camera_info.d",
            "rectify",
        ),
        c(
            "rgb8 is not depth",
            Bad::Unproject(UnprojectDepthRequest {
                depth: Some(Image { encoding: "rgb8".into(), ..depth_image() }),
                camera_info: Some(convert::encode_intrinsics(&small_k(), "cam")),
            }),
            "depth.encoding",
            "",
        ),
        c(
            "depth step too small",
            Bad::Unproject(UnprojectDepthRequest {
                depth: Some(Image { step: 6, data: Bytes::from(vec![1; 18]), ..depth_image() }),
                camera_info: Some(convert::encode_intrinsics(&small_k(), "cam")),
            }),
            "depth.step",
            "",
        ),
        c(
            "depth and camera sizes differ",
            Bad::Unproject(UnprojectDepthRequest {
                depth: Some(depth_image()),
                camera_info: Some(convert::encode_intrinsics(&Intrinsics::KINECT_640X480, "cam")),
            }),
            "depth.width",
            "",
        ),
        c(
            "organised target of the wrong size for its camera",
            register(&|r| {
                r.association = IcpAssociation::Projective as i32;
                r.target = Some(organised_target.clone());
                r.target_camera_info = Some(convert::encode_intrinsics(&Intrinsics::KINECT_640X480, "cam"));
            }),
            "target",
            "640x480",
        ),
    ])
}

async fn call(client: &mut PerceptionServiceClient<Channel>, bad: Bad) -> Result<(), tonic::Status> {
    match bad {
        Bad::Downsample(r) => client.downsample(request(r)).await.map(drop),
        Bad::FitPlanes(r) => client.fit_planes(request(r)).await.map(drop),
        Bad::Register(r) => client.register_clouds(request(*r)).await.map(drop),
        Bad::Unproject(r) => client.unproject_depth(request(r)).await.map(drop),
    }
}

/// Voxel bun0 at 0.02 m: the PCL oracle, as a "server still works" probe.
async fn good_call(client: &mut PerceptionServiceClient<Channel>, good: &PointCloud2) -> anyhow::Result<()> {
    let r = client
        .downsample(request(DownsampleRequest {
            cloud: Some(good.clone()),
            method: Some(Method::VoxelGrid(VoxelGrid { leaf_size_m: 0.02 })),
        }))
        .await?
        .into_inner();
    anyhow::ensure!(r.cloud.map(|c| c.width) == Some(103), "good call returned the wrong cloud");
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_is_invalid_argument_naming_the_field() -> anyhow::Result<()> {
    let server = TestServer::with_backend(BackendChoice::Cpu).await?;
    let mut client = server.client();
    let good = load_cloud("bun0.pcd")?.msg();
    let mut failures = Vec::new();
    let cases = cases()?;
    let n = cases.len();
    for case in cases {
        match call(&mut client, case.request).await {
            Ok(()) => failures.push(format!("{}: succeeded", case.name)),
            Err(s) => {
                let detail = s.get_details_bad_request().map(|b| b.field_violations);
                let detail_field = detail.as_ref().and_then(|v| v.first()).map(|v| v.field.clone());
                let ok = s.code() == tonic::Code::InvalidArgument
                    && s.message().contains(case.field)
                    && s.message().contains(case.contains)
                    && detail_field.as_deref() == Some(case.field);
                println!("{:<45} {:?}: {}", case.name, s.code(), s.message());
                if !ok {
                    failures.push(format!(
                        "{}: {:?} {:?} (detail field {detail_field:?}); wanted INVALID_ARGUMENT naming {:?} with {:?}",
                        case.name,
                        s.code(),
                        s.message(),
                        case.field,
                        case.contains
                    ));
                }
            }
        }
        if let Err(e) = good_call(&mut client, &good).await {
            failures.push(format!("{}: the good call after it failed: {e}", case.name));
        }
    }
    assert!(failures.is_empty(), "{} of {n} cases failed:\n{}", failures.len(), failures.join("\n"));
    server.stop().await
}
