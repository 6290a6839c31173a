//! GetInfo, health and reflection over a real loopback server.

use surrogate_compute::BackendChoice;
use surrogate_proto::v1::{BackendChoice as WireChoice, BackendKind, GetInfoRequest};
use surrogate_tests::{TestServer, request};
use tokio_stream::StreamExt as _;
use tonic_health::pb::HealthCheckRequest;
use tonic_health::pb::health_check_response::ServingStatus;

#[tokio::test]
async fn get_info_reports_cpu_backend() -> anyhow::Result<()> {
    let server = TestServer::with_backend(BackendChoice::Cpu).await?;
    let info = server.client().get_info(request(GetInfoRequest {})).await?.into_inner();
    assert_eq!(info.kind(), BackendKind::Cpu);
    assert_eq!(info.requested(), WireChoice::Cpu);
    assert_eq!(info.device_type, "Cpu");
    assert!(info.gpu_lost_reason.is_empty());
    assert!(!info.service_version.is_empty());
    let limits = info.limits.ok_or_else(|| anyhow::anyhow!("no limits"))?;
    assert_eq!(limits.max_message_bytes, 64 * 1024 * 1024);
    assert_eq!(limits.request_timeout_ms, 30_000);
    server.stop().await
}

#[tokio::test]
async fn health_reports_serving() -> anyhow::Result<()> {
    let server = TestServer::with_backend(BackendChoice::Cpu).await?;
    let mut health = server.health();
    for service in ["surrogate.v1.PerceptionService", ""] {
        let r = health.check(request(HealthCheckRequest { service: service.into() })).await?.into_inner();
        assert_eq!(r.status(), ServingStatus::Serving, "service {service:?}");
    }
    // Unknown services are NOT_FOUND, per the health-checking protocol.
    let err = health.check(request(HealthCheckRequest { service: "nope.Nope".into() })).await.err();
    assert_eq!(err.map(|s| s.code()), Some(tonic::Code::NotFound));
    server.stop().await
}

#[tokio::test]
async fn reflection_lists_and_describes_the_service() -> anyhow::Result<()> {
    use tonic_reflection::pb::v1::ServerReflectionRequest;
    use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
    use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
    use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;

    let server = TestServer::with_backend(BackendChoice::Cpu).await?;
    let mut client = ServerReflectionClient::new(server.channel.clone());
    let requests = vec![
        ServerReflectionRequest {
            host: String::new(),
            message_request: Some(MessageRequest::ListServices(String::new())),
        },
        // Resolving the service needs sensor.proto and the Timestamp import.
        ServerReflectionRequest {
            host: String::new(),
            message_request: Some(MessageRequest::FileContainingSymbol("surrogate.v1.PerceptionService".into())),
        },
    ];
    let mut stream = client.server_reflection_info(request(tokio_stream::iter(requests))).await?.into_inner();

    let Some(MessageResponse::ListServicesResponse(list)) =
        stream.next().await.transpose()?.and_then(|r| r.message_response)
    else {
        anyhow::bail!("expected a list of services");
    };
    let names: Vec<&str> = list.service.iter().map(|s| s.name.as_str()).collect();
    for want in ["surrogate.v1.PerceptionService", "grpc.health.v1.Health"] {
        assert!(names.contains(&want), "{want} missing from {names:?}");
    }

    let Some(MessageResponse::FileDescriptorResponse(files)) =
        stream.next().await.transpose()?.and_then(|r| r.message_response)
    else {
        anyhow::bail!("expected file descriptors");
    };
    let decoded: Vec<prost_types::FileDescriptorProto> =
        files.file_descriptor_proto.iter().map(|b| prost::Message::decode(b.as_slice())).collect::<Result<_, _>>()?;
    let names: Vec<&str> = decoded.iter().map(|f| f.name()).collect();
    assert!(names.contains(&"surrogate/v1/perception_service.proto"), "{names:?}");

    // The v1alpha flavour is served too (older grpcurl builds use it).
    use tonic_reflection::pb::v1alpha::server_reflection_client::ServerReflectionClient as AlphaClient;
    use tonic_reflection::pb::v1alpha::server_reflection_request::MessageRequest as AlphaRequest;
    use tonic_reflection::pb::v1alpha::server_reflection_response::MessageResponse as AlphaResponse;
    let mut alpha = AlphaClient::new(server.channel.clone());
    let mut stream = alpha
        .server_reflection_info(request(tokio_stream::iter(vec![
            tonic_reflection::pb::v1alpha::ServerReflectionRequest {
                host: String::new(),
                message_request: Some(AlphaRequest::ListServices(String::new())),
            },
        ])))
        .await?
        .into_inner();
    let Some(AlphaResponse::ListServicesResponse(list)) =
        stream.next().await.transpose()?.and_then(|r| r.message_response)
    else {
        anyhow::bail!("expected a v1alpha list of services");
    };
    assert!(list.service.iter().any(|s| s.name == "surrogate.v1.PerceptionService"));
    server.stop().await
}

/// gRPC-web over plain HTTP/1.1 (what a browser sends): GetInfo with an
/// empty request frame answers 200 with a grpc-web body whose trailer frame
/// says grpc-status 0.
#[tokio::test]
async fn grpc_web_over_http1_answers() -> anyhow::Result<()> {
    use tokio::io::{AsyncReadExt as _, AsyncWriteExt as _};
    let server = TestServer::with_backend(BackendChoice::Cpu).await?;
    let mut tcp = tokio::net::TcpStream::connect(server.addr).await?;
    let head = format!(
        "POST /surrogate.v1.PerceptionService/GetInfo HTTP/1.1\r\nHost: {}\r\n\
         Content-Type: application/grpc-web+proto\r\nX-Grpc-Web: 1\r\n\
         Content-Length: 5\r\nConnection: close\r\n\r\n",
        server.addr
    );
    tcp.write_all(head.as_bytes()).await?;
    tcp.write_all(&[0, 0, 0, 0, 0]).await?; // uncompressed frame, 0 bytes
    let mut reply = Vec::new();
    tokio::time::timeout(std::time::Duration::from_secs(10), tcp.read_to_end(&mut reply)).await??;
    let text = String::from_utf8_lossy(&reply);
    assert!(text.starts_with("HTTP/1.1 200"), "{text}");
    assert!(text.to_ascii_lowercase().contains("content-type: application/grpc-web"), "{text}");
    assert!(text.contains("grpc-status:0"), "{text}");
    assert!(text.contains("cpu"), "the GetInfo payload names the backend: {text}");
    server.stop().await
}
