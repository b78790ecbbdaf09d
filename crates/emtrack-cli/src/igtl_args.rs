//! The OpenIGTLink options of the commands that stream poses (`serve`, `track --igtl`).

/// `--listen ADDR` / `--igtl ADDR`: `HOST:PORT` (`127.0.0.1:18944`, `[::1]:18944`,
/// `localhost:18944`, `0.0.0.0:18944` for every interface) or a bare port, which
/// means loopback.
pub fn listen_value(text: &str) -> Result<std::net::SocketAddr, String> {
    use std::net::{SocketAddr, ToSocketAddrs};
    let t = text.trim();
    if let Ok(port) = t.parse::<u16>() {
        return Ok(SocketAddr::from(([127, 0, 0, 1], port)));
    }
    if let Ok(addr) = t.parse::<SocketAddr>() {
        return Ok(addr);
    }
    t.to_socket_addrs()
        .ok()
        .and_then(|mut addrs| addrs.next())
        .ok_or_else(|| format!("{text:?} is not HOST:PORT or a port number"))
}

/// `--device NAME`: 1 to 20 printable ASCII characters.
pub fn device_value(text: &str) -> Result<String, String> {
    if text.is_empty() || text.len() > emtrack_igtl::DEVICE_NAME_SIZE {
        return Err(format!(
            "{text:?}: an OpenIGTLink device name has 1 to 20 characters"
        ));
    }
    if !text.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(format!("{text:?}: use printable ASCII without spaces"));
    }
    Ok(text.to_string())
}

/// The OpenIGTLink options of every command that streams poses (`serve`,
/// `track --igtl`).
#[derive(clap::Args, Debug, Clone)]
pub struct IgtlArgs {
    /// OpenIGTLink device name of the pose messages (Slicer names the transform node
    /// after it).
    #[arg(long, value_parser = device_value, default_value = "SensorToTracker")]
    pub device: String,
    /// OpenIGTLink header version: 1 (every client) or 2 (extended header with
    /// TransformStatus metadata).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=2))]
    pub igtl_version: u16,
    /// Messages queued per client; a client that falls this far behind is dropped.
    #[arg(long, default_value_t = 1024, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    pub client_queue: u64,
    /// Clients served at once; further connections are refused (and logged).
    #[arg(long, value_name = "N", default_value_t = emtrack_stream::igtl::DEFAULT_MAX_CLIENTS,
          value_parser = max_clients_value)]
    pub max_clients: usize,
}

/// `--max-clients N`: 1 to 1024 (each client has two threads).
fn max_clients_value(text: &str) -> Result<usize, String> {
    match text.trim().parse::<usize>() {
        Ok(n @ 1..=1024) => Ok(n),
        _ => Err(format!("{text:?}: give a number of clients from 1 to 1024")),
    }
}

impl IgtlArgs {
    /// The server configuration for a listen address.
    pub fn config(&self, listen: std::net::SocketAddr) -> emtrack_stream::ServerConfig {
        let mut c = emtrack_stream::ServerConfig::new(listen);
        c.device_name = self.device.clone();
        c.header_version = self.igtl_version;
        c.queue_messages = self.client_queue as usize;
        c.max_clients = self.max_clients;
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn listen_addresses() {
        assert_eq!(
            listen_value("18944").unwrap(),
            "127.0.0.1:18944".parse().unwrap()
        );
        assert_eq!(listen_value("[::1]:0").unwrap(), "[::1]:0".parse().unwrap());
        assert!(listen_value("0.0.0.0:18944").is_ok());
        assert!(listen_value("localhost:18944").unwrap().ip().is_loopback());
        assert!(listen_value("nowhere").is_err());
        assert!(listen_value("127.0.0.1:99999").is_err());
    }

    #[test]
    fn device_names() {
        assert_eq!(device_value("SensorToTracker").unwrap(), "SensorToTracker");
        assert!(device_value("").is_err());
        assert!(device_value("ABCDEFGHIJKLMNOPQRSTU").is_err());
        assert!(device_value("with space").is_err());
        assert!(device_value("ABCDEFGHIJKLMNOPQRST").is_ok());
    }
}
