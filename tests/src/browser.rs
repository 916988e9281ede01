//! A real browser for the tests of `coordinator view`: Debian's headless
//! `chromium` driven through `chromedriver` (WebDriver, plain HTTP and JSON, so
//! this small client over a TCP stream is all it takes). The tests run
//! JavaScript in the page to read its rendered DOM, and take a screenshot.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{json, Value};

/// A headless chromium under chromedriver, with one WebDriver session.
pub struct Browser {
    driver: Child,
    port: u16,
    session: String,
}

/// The first of `names` found on the PATH or as an absolute path.
fn find(names: &[&str]) -> Option<String> {
    for n in names {
        if Path::new(n).is_absolute() && Path::new(n).exists() {
            return Some(n.to_string());
        }
        let found = Command::new("sh")
            .args(["-c", &format!("command -v {n}")])
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string());
        if found.is_some() {
            return found;
        }
    }
    None
}

impl Browser {
    /// Starts chromedriver and a headless chromium; `Err` says what is missing.
    pub fn start(profile: &Path) -> Result<Browser, String> {
        let chromium = find(&["chromium", "chromium-browser", "google-chrome"])
            .ok_or("no chromium on the PATH (Debian: apt-get install chromium chromium-driver)")?;
        let driver = find(&["chromedriver"])
            .ok_or("no chromedriver on the PATH (Debian: apt-get install chromium-driver)")?;
        let port = crate::free_port();
        let child = Command::new(driver)
            .arg(format!("--port={port}"))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .map_err(|e| format!("starting chromedriver: {e}"))?;
        let mut browser = Browser {
            driver: child,
            port,
            session: String::new(),
        };
        let deadline = Instant::now() + Duration::from_secs(20);
        while TcpStream::connect(("127.0.0.1", port)).is_err() {
            if Instant::now() > deadline {
                return Err("chromedriver did not listen within 20 s".into());
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        // The flags the machine's notes give for a headless chromium as root,
        // on a closed network.
        let args = [
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--disable-dev-shm-usage",
            "--window-size=1400,1500",
        ]
        .iter()
        .map(|s| s.to_string())
        .chain([format!("--user-data-dir={}", profile.display())])
        .collect::<Vec<_>>();
        let caps = json!({"capabilities": {"alwaysMatch": {
            "goog:chromeOptions": {"binary": chromium, "args": args}
        }}});
        // A driver that listens may still reset the first requests while it
        // starts (seen under load): a few tries before giving up.
        let mut tries = 0;
        let answer = loop {
            match browser.call("POST", "/session", Some(&caps)) {
                Err(e) if e.starts_with("chromedriver") && tries < 4 => {
                    tries += 1;
                    std::thread::sleep(Duration::from_secs(1));
                }
                other => break other?,
            }
        };
        browser.session = answer["sessionId"]
            .as_str()
            .ok_or_else(|| format!("no session from chromedriver: {answer}"))?
            .to_string();
        Ok(browser)
    }

    /// Opens `url`.
    pub fn goto(&self, url: &str) -> Result<(), String> {
        self.call("POST", &self.path("url"), Some(&json!({ "url": url })))
            .map(|_| ())
    }

    /// Runs `script` (a function body: `return ...`) in the page; its value.
    pub fn eval(&self, script: &str) -> Result<Value, String> {
        self.call(
            "POST",
            &self.path("execute/sync"),
            Some(&json!({"script": script, "args": []})),
        )
    }

    /// Evaluates `script` every 200 ms until it returns something truthy
    /// (not `null`, `false`, 0 or ""), within `limit`; that value.
    pub fn wait_for(&self, script: &str, limit: Duration) -> Result<Value, String> {
        let deadline = Instant::now() + limit;
        loop {
            let v = self.eval(script)?;
            let truthy = !(v.is_null() || v == json!(false) || v == json!(0) || v == json!(""));
            if truthy {
                return Ok(v);
            }
            if Instant::now() > deadline {
                return Err(format!("`{script}` still {v} after {limit:?}"));
            }
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    /// Saves a PNG screenshot of the page to `file`.
    pub fn screenshot(&self, file: &Path) -> Result<(), String> {
        let v = self.call("GET", &self.path("screenshot"), None)?;
        let png = base64_decode(v.as_str().ok_or("no screenshot")?)?;
        std::fs::write(file, png).map_err(|e| format!("{}: {e}", file.display()))
    }

    fn path(&self, what: &str) -> String {
        format!("/session/{}/{what}", self.session)
    }

    /// One WebDriver command; its `value`, or the driver's error.
    fn call(&self, method: &str, path: &str, body: Option<&Value>) -> Result<Value, String> {
        let body = body.map(|b| b.to_string()).unwrap_or_default();
        let mut s = TcpStream::connect(("127.0.0.1", self.port))
            .map_err(|e| format!("chromedriver: {e}"))?;
        s.set_read_timeout(Some(Duration::from_secs(60))).ok();
        let request = format!(
            "{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n\
             Content-Length: {}\r\nConnection: close\r\n\r\n{body}",
            body.len()
        );
        s.write_all(request.as_bytes())
            .map_err(|e| format!("chromedriver: {e}"))?;
        // Read the head, then exactly the body (chromedriver may keep the
        // connection open whatever the request asks).
        let mut raw = Vec::new();
        let mut buf = [0u8; 64 * 1024];
        let (head, body_start) = loop {
            let n = s.read(&mut buf).map_err(|e| format!("chromedriver: {e}"))?;
            if n == 0 {
                return Err("chromedriver closed the connection".into());
            }
            raw.extend_from_slice(&buf[..n]);
            if let Some(i) = raw.windows(4).position(|w| w == b"\r\n\r\n") {
                break (String::from_utf8_lossy(&raw[..i]).to_string(), i + 4);
            }
        };
        let lower = head.to_ascii_lowercase();
        let length = lower
            .lines()
            .find_map(|l| l.strip_prefix("content-length:"))
            .and_then(|v| v.trim().parse::<usize>().ok());
        let chunked = lower.contains("transfer-encoding: chunked");
        loop {
            let have = raw.len() - body_start;
            let done = match length {
                Some(n) => have >= n,
                None if chunked => raw.ends_with(b"0\r\n\r\n"),
                None => false,
            };
            if done {
                break;
            }
            let n = s.read(&mut buf).map_err(|e| format!("chromedriver: {e}"))?;
            if n == 0 {
                break;
            }
            raw.extend_from_slice(&buf[..n]);
        }
        let body = String::from_utf8_lossy(&raw[body_start..]).to_string();
        let rest = if chunked { dechunk(&body) } else { body };
        let v: Value = serde_json::from_str(&rest)
            .map_err(|e| format!("chromedriver answered {head}: {e}"))?;
        if v["value"]["error"].is_string() {
            return Err(format!(
                "{method} {path}: {} ({})",
                v["value"]["error"], v["value"]["message"]
            ));
        }
        Ok(v["value"].clone())
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        if !self.session.is_empty() {
            let _ = self.call("DELETE", &format!("/session/{}", self.session), None);
        }
        let _ = self.driver.kill();
        let _ = self.driver.wait();
    }
}

fn dechunk(body: &str) -> String {
    let mut out = String::new();
    let mut rest = body;
    while let Some((size, tail)) = rest.split_once("\r\n") {
        let n = usize::from_str_radix(size.trim(), 16).unwrap_or(0);
        if n == 0 || tail.len() < n {
            break;
        }
        out.push_str(&tail[..n]);
        rest = tail[n..].trim_start_matches("\r\n");
    }
    out
}

fn base64_decode(s: &str) -> Result<Vec<u8>, String> {
    let value = |c: u8| -> Option<u32> {
        Some(match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            b'/' => 63,
            _ => return None,
        } as u32)
    };
    let bytes: Vec<u8> = s.bytes().filter(|c| !c.is_ascii_whitespace()).collect();
    let mut out = Vec::with_capacity(bytes.len() * 3 / 4);
    for quad in bytes.chunks(4) {
        let mut acc = 0u32;
        let mut n: usize = 0;
        for &c in quad {
            if c == b'=' {
                break;
            }
            acc = (acc << 6) | value(c).ok_or("not base64")?;
            n += 1;
        }
        acc <<= 6 * (4 - n);
        let got = [(acc >> 16) as u8, (acc >> 8) as u8, acc as u8];
        out.extend_from_slice(&got[..n.saturating_sub(1)]);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    #[test]
    fn base64_decodes_with_and_without_padding() {
        assert_eq!(super::base64_decode("aGVsbG8=").unwrap(), b"hello");
        assert_eq!(super::base64_decode("aGVsbG8h").unwrap(), b"hello!");
        assert_eq!(super::base64_decode("aGk=").unwrap(), b"hi");
        assert!(super::base64_decode("a$==").is_err());
    }

    #[test]
    fn a_chunked_body_is_joined() {
        assert_eq!(
            super::dechunk("4\r\nWiki\r\n5\r\npedia\r\n0\r\n\r\n"),
            "Wikipedia"
        );
    }
}
