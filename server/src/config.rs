//! Server configuration: flags and an optional TOML file map onto [`ServerConfig`],
//! the one place the daemon's defaults live. The binary prints the effective config
//! at start.

use std::net::SocketAddr;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServerConfig {
    /// gRPC listen address. Default 127.0.0.1:50051.
    pub grpc_addr: SocketAddr,
    /// Prometheus `/metrics` HTTP listen address. Default 127.0.0.1:9464.
    pub metrics_addr: SocketAddr,
    /// Directory for curriculum snapshots; none = state lives in memory only.
    /// Default none.
    pub data_dir: Option<PathBuf>,
    /// Seconds between snapshots of curricula that changed. Default 5.
    pub snapshot_interval_secs: f64,
}

impl Default for ServerConfig {
    fn default() -> Self {
        ServerConfig {
            grpc_addr: "127.0.0.1:50051".parse().expect("valid literal"),
            metrics_addr: "127.0.0.1:9464".parse().expect("valid literal"),
            data_dir: None,
            snapshot_interval_secs: 5.0,
        }
    }
}

impl ServerConfig {
    /// Parses a TOML file's text; unknown keys are errors so typos do not pass silently.
    pub fn from_toml(text: &str) -> Result<ServerConfig, toml::de::Error> {
        toml::from_str(text)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("config serialises")
    }

    pub fn validate(&self) -> Result<(), String> {
        if !(self.snapshot_interval_secs.is_finite() && self.snapshot_interval_secs > 0.0) {
            return Err(format!("snapshot_interval_secs: {} must be a finite number > 0", self.snapshot_interval_secs));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_round_trip_and_unknown_keys_rejected() {
        let c = ServerConfig { data_dir: Some("/tmp/x".into()), ..Default::default() };
        assert_eq!(ServerConfig::from_toml(&c.to_toml()).unwrap(), c);
        let partial = ServerConfig::from_toml("grpc_addr = \"0.0.0.0:1234\"").unwrap();
        assert_eq!(partial.grpc_addr.port(), 1234);
        assert_eq!(partial.metrics_addr, ServerConfig::default().metrics_addr);
        let err = ServerConfig::from_toml("grpc_adr = \"0.0.0.0:1\"").unwrap_err().to_string();
        assert!(err.contains("grpc_adr"), "{err}");
    }
}
