//! HTTP hardening at the edge: the security headers every response carries (a CSP that fits
//! the wasm app), the live WebSocket's `Origin` check, and the client address the limiters key
//! on (`X-Forwarded-For` believed only from configured proxies).

use crate::state::{AppState, HttpConfig};
use axum::extract::{Request, State};
use axum::http::{HeaderMap, HeaderValue, header};
use axum::middleware::Next;
use axum::response::Response;
use base64::Engine as _;
use sha2::{Digest, Sha256};
use std::net::IpAddr;
use std::path::Path;
use std::sync::atomic::Ordering;

/// The CSP for the app in `web_dir`: scripts from the server only, plus the inline module
/// that boots the wasm (allowed by its hash, read from `index.html`); `'wasm-unsafe-eval'`
/// lets the browser compile the wasm; no framing, no plugins, no foreign connections.
pub fn csp_for(web_dir: &Path) -> String {
    let index = std::fs::read_to_string(web_dir.join("index.html")).unwrap_or_default();
    let mut hashes = String::new();
    for script in inline_scripts(&index) {
        let digest = Sha256::digest(script.as_bytes());
        hashes.push_str(&format!(
            " 'sha256-{}'",
            base64::engine::general_purpose::STANDARD.encode(digest)
        ));
    }
    // `connect-src blob:`: an export is assembled in the page as an object URL (with its
    // progress shown) and read back from it, by the page or by a test checking what was saved.
    format!(
        "default-src 'self'; script-src 'self' 'wasm-unsafe-eval'{hashes}; \
         style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; connect-src 'self' blob:; \
         font-src 'self'; object-src 'none'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'"
    )
}

/// The contents of `<script>` elements without `src` in an HTML page.
fn inline_scripts(html: &str) -> Vec<&str> {
    let mut out = Vec::new();
    let mut rest = html;
    while let Some(start) = rest.find("<script") {
        let after = &rest[start..];
        let Some(open_end) = after.find('>') else {
            break;
        };
        let tag = &after[..open_end];
        let body = &after[open_end + 1..];
        let Some(close) = body.find("</script>") else {
            break;
        };
        if !tag.contains("src=") {
            out.push(&body[..close]);
        }
        rest = &body[close..];
    }
    out
}

/// Adds the security headers to every response, API and static files alike.
pub async fn security_headers(State(state): State<AppState>, req: Request, next: Next) -> Response {
    let mut res = next.run(req).await;
    let h = res.headers_mut();
    let set = |h: &mut HeaderMap, name: header::HeaderName, value: &str| {
        if let Ok(v) = HeaderValue::from_str(value) {
            h.insert(name, v);
        }
    };
    set(h, header::CONTENT_SECURITY_POLICY, &state.http.csp);
    set(h, header::X_FRAME_OPTIONS, "DENY");
    set(h, header::X_CONTENT_TYPE_OPTIONS, "nosniff");
    set(h, header::REFERRER_POLICY, "no-referrer");
    set(
        h,
        header::HeaderName::from_static("cross-origin-opener-policy"),
        "same-origin",
    );
    if state.http.hsts {
        set(
            h,
            header::STRICT_TRANSPORT_SECURITY,
            "max-age=31536000; includeSubDomains",
        );
    }
    res
}

/// Why a WebSocket handshake's `Origin` is refused.
#[derive(Debug, PartialEq, Eq)]
pub enum OriginRefusal {
    Missing,
    Foreign(String),
}

/// A browser always sends `Origin` on a WebSocket handshake: it must be this server (the
/// request's `Host`, on http or https) or one of `allowed`. A page elsewhere that a signed-in
/// user visits cannot open the live view with their cookie.
pub fn check_origin(headers: &HeaderMap, allowed: &[String]) -> Result<(), OriginRefusal> {
    let origin = headers
        .get(header::ORIGIN)
        .and_then(|v| v.to_str().ok())
        .ok_or(OriginRefusal::Missing)?;
    let host = headers
        .get(header::HOST)
        .and_then(|v| v.to_str().ok())
        .unwrap_or_default();
    let same = [format!("http://{host}"), format!("https://{host}")];
    if !host.is_empty() && same.iter().any(|s| s.eq_ignore_ascii_case(origin)) {
        return Ok(());
    }
    if allowed
        .iter()
        .any(|a| a.trim_end_matches('/').eq_ignore_ascii_case(origin))
    {
        return Ok(());
    }
    Err(OriginRefusal::Foreign(origin.to_owned()))
}

impl HttpConfig {
    pub fn count_origin_refused(&self) {
        self.origin_refused.fetch_add(1, Ordering::Relaxed);
    }

    /// The client a request comes from: the socket's peer, unless that peer is a trusted
    /// proxy, in which case the right-most `X-Forwarded-For` entry that is not itself a
    /// trusted proxy (entries further left are the client's to write, so never believed).
    pub fn client_ip(&self, peer: Option<IpAddr>, headers: &HeaderMap) -> Option<IpAddr> {
        let peer = peer?;
        let trusted = |ip: IpAddr| self.trusted_proxies.iter().any(|c| c.contains(ip));
        if !trusted(peer) {
            return Some(peer);
        }
        let mut client = peer;
        for value in headers.get_all("x-forwarded-for").iter().rev() {
            let Ok(text) = value.to_str() else {
                return Some(client);
            };
            for part in text.rsplit(',') {
                let Ok(ip) = part.trim().parse::<IpAddr>() else {
                    return Some(client);
                };
                client = ip;
                if !trusted(ip) {
                    return Some(ip);
                }
            }
        }
        Some(client)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::Cidr;

    fn cidr(s: &str) -> Cidr {
        s.parse().unwrap()
    }

    fn xff(values: &[&str]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for v in values {
            h.append("x-forwarded-for", HeaderValue::from_str(v).unwrap());
        }
        h
    }

    #[test]
    fn forwarded_for_is_believed_only_from_a_trusted_proxy() {
        let cfg = HttpConfig {
            trusted_proxies: vec![cidr("10.0.0.0/8")],
            ..Default::default()
        };
        let ip = |s: &str| Some(s.parse::<IpAddr>().unwrap());
        // Not a proxy: the header is the client's own invention.
        assert_eq!(
            cfg.client_ip(ip("203.0.113.9"), &xff(&["1.2.3.4"])),
            ip("203.0.113.9")
        );
        // From the proxy: the address it saw.
        assert_eq!(
            cfg.client_ip(ip("10.0.0.2"), &xff(&["198.51.100.7"])),
            ip("198.51.100.7")
        );
        // A spoofed entry on the left is passed over for the one the proxy appended.
        assert_eq!(
            cfg.client_ip(ip("10.0.0.2"), &xff(&["6.6.6.6, 198.51.100.7"])),
            ip("198.51.100.7")
        );
        // Chained proxies are walked through; garbage stops at the last good hop.
        assert_eq!(
            cfg.client_ip(ip("10.0.0.2"), &xff(&["198.51.100.7", "10.0.0.3"])),
            ip("198.51.100.7")
        );
        assert_eq!(
            cfg.client_ip(ip("10.0.0.2"), &xff(&["not-an-ip"])),
            ip("10.0.0.2")
        );
        // Off by default.
        assert_eq!(
            HttpConfig::default().client_ip(ip("10.0.0.2"), &xff(&["198.51.100.7"])),
            ip("10.0.0.2")
        );
    }

    #[test]
    fn the_origin_must_be_this_server_or_an_allowed_one() {
        let mut h = HeaderMap::new();
        h.insert(header::HOST, HeaderValue::from_static("nmt.example:8080"));
        assert_eq!(check_origin(&h, &[]), Err(OriginRefusal::Missing));
        h.insert(
            header::ORIGIN,
            HeaderValue::from_static("http://nmt.example:8080"),
        );
        assert_eq!(check_origin(&h, &[]), Ok(()));
        h.insert(
            header::ORIGIN,
            HeaderValue::from_static("https://evil.example"),
        );
        assert_eq!(
            check_origin(&h, &[]),
            Err(OriginRefusal::Foreign("https://evil.example".into()))
        );
        assert_eq!(check_origin(&h, &["https://evil.example/".into()]), Ok(()));
    }

    #[test]
    fn the_csp_allows_the_boot_script_by_its_hash_and_wasm_compilation() {
        let dir = tempfile::tempdir().unwrap();
        let boot = r#"import init from "/web.js"; init({ module_or_path: "/web_bg.wasm" });"#;
        std::fs::write(
            dir.path().join("index.html"),
            format!(
                "<html><script src=\"/x.js\"></script><script type=\"module\">{boot}</script></html>"
            ),
        )
        .unwrap();
        let csp = csp_for(dir.path());
        let hash = base64::engine::general_purpose::STANDARD.encode(Sha256::digest(boot));
        assert!(csp.contains(&format!("'sha256-{hash}'")), "{csp}");
        assert!(csp.contains("'wasm-unsafe-eval'"));
        assert!(csp.contains("frame-ancestors 'none'"));
        assert!(!csp.contains("'unsafe-eval'"));
        assert_eq!(csp.matches("'sha256-").count(), 1, "{csp}");
    }
}
