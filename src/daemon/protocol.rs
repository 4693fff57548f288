//! The socket protocol (shared/design.md 6.2): gpsd-style requests, one JSON object per line.
//!
//! Requests are `?NAME;` or `?NAME={json}` on one line of at most [`MAX_REQUEST`] bytes.
//! Every reply is one JSON object with a `class`. Besides the classes of the design
//! (`VERSION`, `STATE`, `WATCH`, `DEVICES`, `STATS`, `ERROR`), the server sends `STATUS` when
//! the source changes state or an estimate becomes unavailable, and `OVERFLOW` before the next
//! message when a client's queue was full and states were dropped for it.

use serde::Serialize;

/// Protocol version, major: changes only for changes old clients cannot follow.
pub const PROTO_MAJOR: u32 = 1;
/// Protocol version, minor: bumped when messages or fields are added.
pub const PROTO_MINOR: u32 = 0;
/// Longest request line accepted, bytes (without the newline).
pub const MAX_REQUEST: usize = 256;

/// A parsed request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request {
    /// `?VERSION;`
    Version,
    /// `?STATE;` (also `?POLL;`, as gpsd clients write it).
    State,
    /// `?WATCH;` reports the policy; `?WATCH={"enable":bool}` sets it.
    Watch(Option<bool>),
    /// `?DEVICES;`
    Devices,
    /// `?STATS;`
    Stats,
}

/// Known request names, for error messages.
pub const KNOWN: &str = "?VERSION; ?STATE; ?WATCH={\"enable\":true|false} ?DEVICES; ?STATS;";

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct WatchArgs {
    enable: Option<bool>,
    // Accepted for gpsd clients, which always send it; inflink only speaks JSON.
    #[allow(dead_code)]
    json: Option<bool>,
}

/// Parses one request line (without its newline).
///
/// # Errors
/// A message for an `ERROR` reply.
pub fn parse(line: &str) -> Result<Request, String> {
    let line = line.trim();
    let body = line
        .strip_prefix('?')
        .ok_or_else(|| format!("requests start with '?' (known: {KNOWN})"))?;
    let body = body.strip_suffix(';').unwrap_or(body);
    let (name, arg) = match body.split_once('=') {
        Some((n, a)) => (n, Some(a)),
        None => (body, None),
    };
    let no_arg = |r: Request| match arg {
        None => Ok(r),
        Some(_) => Err(format!("?{name} takes no argument")),
    };
    match name {
        "VERSION" => no_arg(Request::Version),
        "STATE" | "POLL" => no_arg(Request::State),
        "DEVICES" => no_arg(Request::Devices),
        "STATS" => no_arg(Request::Stats),
        "WATCH" => match arg {
            None => Ok(Request::Watch(None)),
            Some(a) => serde_json::from_str::<WatchArgs>(a)
                .map(|w| Request::Watch(w.enable))
                .map_err(|e| format!("?WATCH argument: {e}")),
        },
        _ => Err(format!(
            "unknown request \"{}\" (known: {KNOWN})",
            truncate(line, 40)
        )),
    }
}

/// One line of a client's input, as [`RequestLines`] finds it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Line<'a> {
    /// A complete line, without its newline (and without any carriage returns).
    Request(&'a [u8]),
    /// A line that grew past [`MAX_REQUEST`] bytes: refused once; what follows up to its
    /// newline is skipped.
    TooLong,
}

/// Splits the bytes a client sends, in whatever pieces they arrive, into request lines of at
/// most [`MAX_REQUEST`] bytes. Holds at most that many bytes between calls, so a client
/// cannot make the server buffer without bound.
#[derive(Debug, Default)]
pub struct RequestLines {
    input: Vec<u8>,
    discarding: bool,
}

impl RequestLines {
    /// A splitter with its buffer allocated.
    pub fn new() -> Self {
        Self {
            input: Vec::with_capacity(MAX_REQUEST),
            discarding: false,
        }
    }

    /// Feeds `bytes`, calling `line` for each line they complete and once for each line
    /// that grows too long.
    pub fn push(&mut self, bytes: &[u8], mut line: impl FnMut(Line<'_>)) {
        for &b in bytes {
            if b == b'\n' {
                if !self.discarding {
                    line(Line::Request(&self.input));
                }
                self.discarding = false;
                self.input.clear();
            } else if self.discarding || b == b'\r' {
                // A CRLF line is the same request as an LF one.
            } else if self.input.len() >= MAX_REQUEST {
                self.discarding = true;
                self.input.clear();
                line(Line::TooLong);
            } else {
                self.input.push(b);
            }
        }
    }
}

fn truncate(s: &str, n: usize) -> &str {
    match s.char_indices().nth(n) {
        Some((i, _)) => &s[..i],
        None => s,
    }
}

/// Serialises `v` as one line with its newline.
pub fn line(v: &impl Serialize) -> Vec<u8> {
    let mut out = serde_json::to_vec(v).unwrap_or_else(|_| b"{\"class\":\"ERROR\"}".to_vec());
    out.push(b'\n');
    out
}

/// The `VERSION` greeting.
#[derive(Debug, Serialize)]
pub struct Version {
    /// `"VERSION"`.
    pub class: &'static str,
    /// inflink's version.
    pub release: &'static str,
    /// [`PROTO_MAJOR`].
    pub proto_major: u32,
    /// [`PROTO_MINOR`].
    pub proto_minor: u32,
}

impl Version {
    /// This build's.
    pub fn current() -> Self {
        Self {
            class: "VERSION",
            release: env!("CARGO_PKG_VERSION"),
            proto_major: PROTO_MAJOR,
            proto_minor: PROTO_MINOR,
        }
    }
}

/// An `ERROR` reply.
#[derive(Debug, Serialize)]
pub struct Error<'a> {
    /// `"ERROR"`.
    pub class: &'static str,
    /// What was wrong.
    pub message: &'a str,
}

/// An `ERROR` line.
pub fn error(message: &str) -> Vec<u8> {
    line(&Error {
        class: "ERROR",
        message,
    })
}

/// The `WATCH` reply.
#[derive(Debug, Serialize)]
pub struct Watch {
    /// `"WATCH"`.
    pub class: &'static str,
    /// Whether every state is streamed to this client.
    pub enable: bool,
}

/// A `STATUS` message.
#[derive(Debug, Serialize)]
pub struct Status<'a> {
    /// `"STATUS"`.
    pub class: &'static str,
    /// The source's state: `starting`, `streaming`, `stalled`, `disconnected`, `ended`,
    /// `failed`, or `stopping` when the daemon shuts down.
    pub state: &'a str,
    /// What happened.
    pub message: &'a str,
}

/// An `OVERFLOW` notice: states this client's queue had no room for.
#[derive(Debug, Serialize)]
pub struct Overflow {
    /// `"OVERFLOW"`.
    pub class: &'static str,
    /// States dropped since the last notice.
    pub dropped: u64,
    /// States dropped for this client in all.
    pub total: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_parse_as_gpsd_writes_them() {
        assert_eq!(parse("?STATE;"), Ok(Request::State));
        assert_eq!(parse("?POLL;"), Ok(Request::State));
        assert_eq!(parse("  ?DEVICES;\r"), Ok(Request::Devices));
        assert_eq!(parse("?STATS"), Ok(Request::Stats));
        assert_eq!(parse("?VERSION;"), Ok(Request::Version));
        assert_eq!(parse("?WATCH;"), Ok(Request::Watch(None)));
        assert_eq!(
            parse("?WATCH={\"enable\":true};"),
            Ok(Request::Watch(Some(true)))
        );
        assert_eq!(
            parse("?WATCH={\"enable\":false,\"json\":true}"),
            Ok(Request::Watch(Some(false)))
        );
    }

    #[test]
    fn bad_requests_are_named() {
        let e = parse("?FOO;").unwrap_err();
        assert!(
            e.contains("unknown request \"?FOO;\"") && e.contains("?STATE;"),
            "{e}"
        );
        let e = parse("STATE").unwrap_err();
        assert!(e.contains("start with '?'"), "{e}");
        let e = parse("?WATCH={\"enable\":1}").unwrap_err();
        assert!(e.contains("?WATCH argument"), "{e}");
        let e = parse("?WATCH={\"enabled\":true}").unwrap_err();
        assert!(e.contains("unknown field"), "{e}");
        let e = parse("?STATE=1;").unwrap_err();
        assert!(e.contains("takes no argument"), "{e}");
    }

    /// The lines `bytes` make when fed in pieces of `piece` bytes, `None` for a refusal.
    fn lines_of(bytes: &[u8], piece: usize) -> Vec<Option<Vec<u8>>> {
        let (mut split, mut out) = (RequestLines::new(), Vec::new());
        for chunk in bytes.chunks(piece) {
            split.push(chunk, |l| {
                out.push(match l {
                    Line::Request(r) => Some(r.to_vec()),
                    Line::TooLong => None,
                })
            });
        }
        out
    }

    #[test]
    fn lines_are_the_same_however_the_bytes_arrive() {
        let long = vec![b'x'; MAX_REQUEST + 10];
        let mut bytes = b"?STATE;\r\n\n".to_vec();
        bytes.extend_from_slice(&long);
        bytes.extend_from_slice(b"\n?STATS;\n?VERS");
        let want = vec![
            Some(b"?STATE;".to_vec()),
            Some(Vec::new()),
            None,
            Some(b"?STATS;".to_vec()),
        ];
        for piece in [1, 2, 7, MAX_REQUEST, bytes.len()] {
            assert_eq!(lines_of(&bytes, piece), want, "in pieces of {piece}");
        }
        // A line of exactly the limit is a request; one byte more is refused.
        let mut at = vec![b'y'; MAX_REQUEST];
        at.push(b'\n');
        assert_eq!(lines_of(&at, 5), vec![Some(at[..MAX_REQUEST].to_vec())]);
        at.insert(0, b'y');
        assert_eq!(lines_of(&at, 5), vec![None]);
    }
}
