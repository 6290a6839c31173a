//! `surrogate serve`: run the perception gRPC service.

use std::net::SocketAddr;
use std::time::Duration;

use clap::{Parser, Subcommand};
use surrogate_compute::BackendChoice;
use surrogate_service::server::{self, ServerConfig};

#[derive(Debug, Parser)]
#[command(name = "surrogate", version, about = "Surrogate perception gRPC service")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Serve surrogate.v1.PerceptionService, grpc.health.v1 and reflection.
    Serve {
        /// Address to listen on.
        #[arg(long, default_value = "127.0.0.1:50051")]
        addr: SocketAddr,
        /// Compute backend: auto (GPU if any, else CPU), gpu (or fail), cpu.
        #[arg(long, default_value = "auto", value_parser = parse_backend)]
        backend: BackendChoice,
        /// Largest request/response message, in MiB.
        #[arg(long, default_value_t = (server::DEFAULT_MAX_MESSAGE_BYTES >> 20) as u64)]
        max_message_mib: u64,
        /// Server-side deadline of every call, in seconds.
        #[arg(long, default_value_t = server::DEFAULT_REQUEST_TIMEOUT.as_secs())]
        request_timeout_secs: u64,
    },
}

fn parse_backend(s: &str) -> Result<BackendChoice, String> {
    s.parse()
}

/// Errors print as one readable chain (no backtrace) and exit with 1.
fn main() -> std::process::ExitCode {
    match real_main() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("surrogate: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn real_main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match cli.command {
        Command::Serve { addr, backend, max_message_mib, request_timeout_secs } => {
            let max_message_bytes = usize::try_from(max_message_mib.saturating_mul(1 << 20))
                .map_err(|_| anyhow::anyhow!("--max-message-mib {max_message_mib} is too large"))?;
            if max_message_bytes == 0 || request_timeout_secs == 0 {
                anyhow::bail!("--max-message-mib and --request-timeout-secs must be > 0");
            }
            let config = ServerConfig {
                addr,
                backend,
                max_message_bytes,
                request_timeout: Duration::from_secs(request_timeout_secs),
                ..ServerConfig::default()
            };
            tokio::runtime::Builder::new_multi_thread().enable_all().build()?.block_on(server::run(config))
        }
    }
}
