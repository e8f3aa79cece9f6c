//! `drow view`'s page: one self-contained HTML file (no CDN, no downloads) that connects to the
//! viewer's WebSocket and draws the scan, the detections and the tracks, served over HTTP by a
//! small server thread.

use drow_core::error::{Error, Result};
use std::sync::Arc;
use std::thread::JoinHandle;

/// The page, with `"__DROW_WS_PORT__"` where the viewer's port goes.
pub const PAGE: &str = include_str!("page.html");

/// The page for a viewer on `ws_port` of the page's own host (`?ws=URL` overrides it).
pub fn page_for(ws_port: u16) -> String {
    PAGE.replace("\"__DROW_WS_PORT__\"", &ws_port.to_string())
}

/// The HTTP server of the page, until dropped.
pub struct PageServer {
    server: Arc<tiny_http::Server>,
    thread: Option<JoinHandle<()>>,
    /// Where to open it.
    pub url: String,
}

impl PageServer {
    /// Serves the page on `listen` (`HOST:PORT`; port 0 picks a free one) for the viewer on
    /// `ws_port`.
    pub fn start(listen: &str, ws_port: u16) -> Result<Self> {
        let server = tiny_http::Server::http(listen).map_err(|e| Error::Invalid(format!("cannot serve the page on {listen}: {e}")))?;
        let addr = server.server_addr().to_ip().ok_or_else(|| Error::Invalid(format!("the page address {listen} is not an IP address")))?;
        let host = if addr.ip().is_unspecified() { "127.0.0.1".to_string() } else { addr.ip().to_string() };
        let url = format!("http://{host}:{}/", addr.port());
        let server = Arc::new(server);
        let page = page_for(ws_port);
        let serving = server.clone();
        let thread = std::thread::Builder::new()
            .name("drow-view-http".into())
            .spawn(move || {
                for request in serving.incoming_requests() {
                    let response = match (request.method(), request.url().split('?').next().unwrap_or("/")) {
                        (tiny_http::Method::Get, "/" | "/index.html") => tiny_http::Response::from_string(page.clone())
                            .with_header(tiny_http::Header::from_bytes("Content-Type", "text/html; charset=utf-8").expect("a valid header")),
                        _ => tiny_http::Response::from_string("not found: drow view serves / only").with_status_code(404),
                    };
                    if let Err(e) = request.respond(response) {
                        tracing::debug!("drow view: a client left mid-response: {e}");
                    }
                }
            })
            .map_err(|e| Error::Invalid(format!("cannot start the page server's thread: {e}")))?;
        Ok(PageServer { server, thread: Some(thread), url })
    }
}

impl Drop for PageServer {
    fn drop(&mut self) {
        self.server.unblock();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_page_is_self_contained_and_gets_the_port() {
        let page = page_for(9123);
        assert!(page.contains(":${9123}"), "the port is substituted");
        assert!(!page.contains("__DROW_WS_PORT__"));
        for outside in ["src=\"http", "href=\"http", "url(", "import "] {
            assert!(!page.contains(outside), "the page loads nothing from outside ({outside})");
        }
    }

    #[test]
    fn the_server_serves_the_page_and_nothing_else() {
        use std::io::{Read, Write};
        let server = PageServer::start("127.0.0.1:0", 8765).unwrap();
        let get = |path: &str| {
            let addr = server.url.trim_start_matches("http://").trim_end_matches('/').to_string();
            let mut s = std::net::TcpStream::connect(addr).unwrap();
            write!(s, "GET {path} HTTP/1.0\r\n\r\n").unwrap();
            let mut body = String::new();
            s.read_to_string(&mut body).unwrap();
            body
        };
        let page = get("/?prefix=demo");
        assert!(page.starts_with("HTTP/1.0 200") || page.starts_with("HTTP/1.1 200"), "{}", &page[..40]);
        assert!(page.contains("foxglove.sdk.v1"));
        assert!(get("/other").contains(" 404 "));
    }
}
