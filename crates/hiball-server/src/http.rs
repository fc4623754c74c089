//! The little HTTP/1.1 (RFC 9112) the viewer needs: parse one request head, answer with a
//! complete response and close (`Connection: close`), or accept a WebSocket upgrade (RFC 6455
//! §4.2). Pure functions, no I/O; [`super::web`] does the sockets.
//!
//! The viewer's page and scripts are compiled into the binary ([`asset`]), so `hiball serve`
//! needs no files at run time.

use super::ws;

/// Largest request head we read (request line and headers), bytes. Chosen: a browser's
/// upgrade request is under 1 kB; 8 kB is what many servers allow.
pub const MAX_HEAD_LEN: usize = 8192;
/// Most headers in one request. Chosen: browsers send about 15.
pub const MAX_HEADERS: usize = 64;

/// A parsed request head.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Request {
    /// The method, e.g. `GET`.
    pub method: String,
    /// The request target as sent, e.g. `/viewer.js?v=1`.
    pub target: String,
    /// Headers in order, names as sent.
    pub headers: Vec<(String, String)>,
}

impl Request {
    /// The first value of header `name` (case-insensitive), trimmed.
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers.iter().find(|(n, _)| n.eq_ignore_ascii_case(name)).map(|(_, v)| v.trim())
    }
    /// Whether the comma-separated header `name` holds `token` (case-insensitive), e.g.
    /// `Connection: keep-alive, Upgrade`.
    pub fn has_token(&self, name: &str, token: &str) -> bool {
        self.headers
            .iter()
            .filter(|(n, _)| n.eq_ignore_ascii_case(name))
            .any(|(_, v)| v.split(',').any(|t| t.trim().eq_ignore_ascii_case(token)))
    }
    /// The path part of the target (before any `?`).
    pub fn path(&self) -> &str {
        self.target.split(['?', '#']).next().unwrap_or("")
    }
}

/// A refused request: the status to answer with and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HttpError {
    /// HTTP status code.
    pub status: u16,
    /// A one-line reason, also the response body.
    pub reason: String,
}

fn refuse(status: u16, reason: impl Into<String>) -> HttpError {
    HttpError { status, reason: reason.into() }
}

/// Parse a request head from the front of `buf`. `Ok(None)`: the blank line ending it has not
/// arrived yet (and the head is still under [`MAX_HEAD_LEN`]). Returns the request and the bytes
/// of its head. A request with a body is refused: the viewer only GETs.
pub fn parse_request(buf: &[u8]) -> Result<Option<(Request, usize)>, HttpError> {
    let Some(end) = buf.windows(4).position(|w| w == b"\r\n\r\n") else {
        if buf.len() > MAX_HEAD_LEN {
            return Err(refuse(431, format!("request head longer than {MAX_HEAD_LEN} bytes")));
        }
        return Ok(None);
    };
    if end + 4 > MAX_HEAD_LEN {
        return Err(refuse(431, format!("request head longer than {MAX_HEAD_LEN} bytes")));
    }
    let head = std::str::from_utf8(&buf[..end]).map_err(|_| refuse(400, "request head is not UTF-8"))?;
    let mut lines = head.split("\r\n");
    let line = lines.next().unwrap_or("");
    let parts: Vec<&str> = line.split(' ').collect();
    let [method, target, version] = parts[..] else {
        return Err(refuse(400, format!("malformed request line {:?}", truncate(line))));
    };
    if method.is_empty() || !method.bytes().all(|b| b.is_ascii_uppercase()) {
        return Err(refuse(400, format!("malformed method {:?}", truncate(method))));
    }
    if !target.starts_with('/') {
        return Err(refuse(400, format!("request target {:?} is not an absolute path", truncate(target))));
    }
    match version {
        "HTTP/1.1" | "HTTP/1.0" => {}
        v if v.starts_with("HTTP/") => return Err(refuse(505, format!("{} is not supported (HTTP/1.1 only)", truncate(v)))),
        v => return Err(refuse(400, format!("malformed HTTP version {:?}", truncate(v)))),
    }
    let mut headers = Vec::new();
    for l in lines {
        let Some((name, value)) = l.split_once(':') else {
            return Err(refuse(400, format!("malformed header line {:?}", truncate(l))));
        };
        let token = |c: u8| c.is_ascii_alphanumeric() || b"!#$%&'*+-.^_`|~".contains(&c);
        if name.is_empty() || !name.bytes().all(token) {
            return Err(refuse(400, format!("malformed header name {:?}", truncate(name))));
        }
        if headers.len() == MAX_HEADERS {
            return Err(refuse(431, format!("more than {MAX_HEADERS} headers")));
        }
        headers.push((name.to_string(), value.trim().to_string()));
    }
    let req = Request { method: method.to_string(), target: target.to_string(), headers };
    if req.header("Transfer-Encoding").is_some() || req.header("Content-Length").is_some_and(|v| v != "0") {
        return Err(refuse(400, "request bodies are not accepted"));
    }
    if version == "HTTP/1.1" && req.header("Host").is_none() {
        return Err(refuse(400, "HTTP/1.1 request without a Host header"));
    }
    Ok(Some((req, end + 4)))
}

fn truncate(s: &str) -> &str {
    let mut end = s.len().min(60);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    &s[..end]
}

/// The reason phrase of a status code we send.
pub fn status_text(status: u16) -> &'static str {
    match status {
        101 => "Switching Protocols",
        200 => "OK",
        400 => "Bad Request",
        404 => "Not Found",
        405 => "Method Not Allowed",
        408 => "Request Timeout",
        426 => "Upgrade Required",
        431 => "Request Header Fields Too Large",
        503 => "Service Unavailable",
        505 => "HTTP Version Not Supported",
        _ => "Error",
    }
}

/// A complete response that closes the connection: status line, `Content-Type`,
/// `Content-Length`, `Cache-Control: no-store` (a page from an older build must not linger),
/// `extra` headers (each `Name: value`), then `body` unless `head_only` (a HEAD request).
pub fn response(status: u16, content_type: &str, body: &[u8], extra: &[&str], head_only: bool) -> Vec<u8> {
    let mut out = format!(
        "HTTP/1.1 {status} {}\r\nContent-Type: {content_type}\r\nContent-Length: {}\r\nCache-Control: no-store\r\nConnection: close\r\n",
        status_text(status),
        body.len()
    )
    .into_bytes();
    for h in extra {
        out.extend_from_slice(h.as_bytes());
        out.extend_from_slice(b"\r\n");
    }
    out.extend_from_slice(b"\r\n");
    if !head_only {
        out.extend_from_slice(body);
    }
    out
}

/// An error response with the reason as a plain-text body.
pub fn error_response(e: &HttpError) -> Vec<u8> {
    let extra: &[&str] = match e.status {
        405 => &["Allow: GET, HEAD"],
        426 => &["Upgrade: websocket", "Sec-WebSocket-Version: 13"],
        _ => &[],
    };
    let body = format!("{} {}: {}\n", e.status, status_text(e.status), e.reason);
    response(e.status, "text/plain; charset=utf-8", body.as_bytes(), extra, false)
}

/// The viewer's files, compiled in: `(content type, contents)` for a path.
pub fn asset(path: &str) -> Option<(&'static str, &'static str)> {
    Some(match path {
        "/" | "/index.html" => ("text/html; charset=utf-8", include_str!("viewer/index.html")),
        "/viewer.js" => ("text/javascript; charset=utf-8", include_str!("viewer/viewer.js")),
        "/viewer.css" => ("text/css; charset=utf-8", include_str!("viewer/viewer.css")),
        "/favicon.ico" => ("image/svg+xml", include_str!("viewer/favicon.svg")),
        _ => return None,
    })
}

/// Check a WebSocket opening handshake (RFC 6455 §4.2.1) and return the `101` response that
/// accepts it (§4.2.2). A request that is not an upgrade gets 426; a wrong version gets 426
/// with `Sec-WebSocket-Version: 13`; anything else malformed gets 400.
pub fn websocket_accept(req: &Request) -> Result<Vec<u8>, HttpError> {
    if req.method != "GET" {
        return Err(refuse(405, "a WebSocket handshake is a GET"));
    }
    if !req.has_token("Upgrade", "websocket") || !req.has_token("Connection", "Upgrade") {
        return Err(refuse(426, "this is the WebSocket endpoint: send Upgrade: websocket"));
    }
    if req.header("Sec-WebSocket-Version") != Some("13") {
        return Err(refuse(426, format!("Sec-WebSocket-Version {:?} is not 13", req.header("Sec-WebSocket-Version").unwrap_or(""))));
    }
    let key = req.header("Sec-WebSocket-Key").ok_or_else(|| refuse(400, "no Sec-WebSocket-Key"))?;
    if !ws::key_is_valid(key) {
        return Err(refuse(400, format!("Sec-WebSocket-Key {:?} is not 16 bytes of base64", truncate(key))));
    }
    Ok(format!(
        "HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Accept: {}\r\n\r\n",
        ws::accept_key(key)
    )
    .into_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Option<(Request, usize)>, HttpError> {
        parse_request(text.as_bytes())
    }

    #[test]
    fn parses_a_browser_request() {
        let text = "GET /viewer.js?v=2 HTTP/1.1\r\nHost: localhost:8080\r\nConnection: keep-alive, Upgrade\r\nAccept: */*\r\n\r\nrest";
        let (req, used) = parse(text).unwrap().unwrap();
        assert_eq!(used, text.len() - 4);
        assert_eq!((req.method.as_str(), req.path()), ("GET", "/viewer.js"));
        assert_eq!(req.header("host"), Some("localhost:8080"));
        assert!(req.has_token("connection", "upgrade") && !req.has_token("connection", "close"));
        // Incomplete: wait.
        assert_eq!(parse("GET / HTTP/1.1\r\nHost: x\r\n"), Ok(None));
    }

    #[test]
    fn bad_requests_get_their_status() {
        let cases = [
            ("GET /\r\n\r\n", 400),
            ("get / HTTP/1.1\r\nHost: x\r\n\r\n", 400),
            ("GET http://x/ HTTP/1.1\r\nHost: x\r\n\r\n", 400),
            ("GET / HTTP/2.0\r\nHost: x\r\n\r\n", 505),
            ("GET / FTP/1.0\r\n\r\n", 400),
            ("GET / HTTP/1.1\r\n\r\n", 400),
            ("GET / HTTP/1.1\r\nHost x\r\n\r\n", 400),
            ("GET / HTTP/1.1\r\nBad Name: x\r\nHost: x\r\n\r\n", 400),
            ("POST / HTTP/1.1\r\nHost: x\r\nContent-Length: 5\r\n\r\nhello", 400),
        ];
        for (text, status) in cases {
            assert_eq!(parse(text).unwrap_err().status, status, "{text:?}");
        }
        let huge = format!("GET / HTTP/1.1\r\nHost: x\r\nX: {}\r\n\r\n", "a".repeat(MAX_HEAD_LEN));
        assert_eq!(parse(&huge).unwrap_err().status, 431);
        assert_eq!(parse_request(&vec![b'a'; MAX_HEAD_LEN + 1]).unwrap_err().status, 431);
        assert_eq!(parse_request(b"GET /\xff HTTP/1.1\r\n\r\n").unwrap_err().status, 400);
    }

    #[test]
    fn websocket_handshake_of_rfc_6455() {
        let text = "GET /ws HTTP/1.1\r\nHost: server.example.com\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nOrigin: http://example.com\r\nSec-WebSocket-Version: 13\r\n\r\n";
        let (req, _) = parse(text).unwrap().unwrap();
        let resp = String::from_utf8(websocket_accept(&req).unwrap()).unwrap();
        assert!(resp.starts_with("HTTP/1.1 101 Switching Protocols\r\n"));
        assert!(resp.contains("\r\nSec-WebSocket-Accept: s3pPLMBiTxaQ9kYGzzhZRbK+xOo=\r\n"));
        // Not an upgrade, wrong version, bad key.
        let plain = parse("GET /ws HTTP/1.1\r\nHost: x\r\n\r\n").unwrap().unwrap().0;
        assert_eq!(websocket_accept(&plain).unwrap_err().status, 426);
        let v8 = parse(&text.replace("Version: 13", "Version: 8")).unwrap().unwrap().0;
        let e = websocket_accept(&v8).unwrap_err();
        assert_eq!(e.status, 426);
        assert!(String::from_utf8(error_response(&e)).unwrap().contains("Sec-WebSocket-Version: 13\r\n"));
        let bad_key = parse(&text.replace("dGhlIHNhbXBsZSBub25jZQ==", "short")).unwrap().unwrap().0;
        assert_eq!(websocket_accept(&bad_key).unwrap_err().status, 400);
    }

    #[test]
    fn assets_are_compiled_in() {
        let (ty, html) = asset("/").unwrap();
        assert!(ty.starts_with("text/html") && html.contains("viewer.js"));
        assert!(asset("/viewer.js").unwrap().1.contains("hiballState"));
        assert!(asset("/etc/passwd").is_none() && asset("/../Cargo.toml").is_none());
        let r = String::from_utf8(response(200, "text/plain", b"abc", &[], true)).unwrap();
        assert!(r.contains("Content-Length: 3\r\n") && r.ends_with("\r\n\r\n"));
    }
}
