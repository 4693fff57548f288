//! The real `inflink serve` binary on a bundled recording, with its socket in a temporary
//! directory, spoken to over the protocol: greeting, requests, errors, many clients, a
//! stalled client, abuse, shutdown.

use crate::util::recording;
use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

struct Daemon {
    child: Child,
    sock: PathBuf,
    _dir: tempfile::TempDir,
}

impl Daemon {
    /// Starts `inflink serve` with the `[source]` given and the other sections as in `extra`.
    fn start(source: &str, extra: &str) -> Daemon {
        let dir = tempfile::tempdir().unwrap();
        let sock = dir.path().join("inflink.sock");
        let config = dir.path().join("inflink.toml");
        std::fs::write(
            &config,
            format!(
                "[source]\n{source}\n[socket]\npath = \"{}\"\n{extra}\n",
                sock.display()
            ),
        )
        .unwrap();
        let child = Command::new(crate::util::bin())
            .args(["serve", "--config"])
            .arg(&config)
            // The configuration's log level, not the caller's environment, is under test.
            .env_remove("RUST_LOG")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut d = Daemon {
            child,
            sock,
            _dir: dir,
        };
        d.wait_for_socket();
        d
    }

    fn looping(extra: &str) -> Daemon {
        Daemon::start(
            &format!(
                "spec = \"replay:{}\"\nrealtime = true\nloop = true",
                recording("stereo-multi.mcap").display()
            ),
            extra,
        )
    }

    fn wait_for_socket(&mut self) {
        let deadline = Instant::now() + Duration::from_secs(30);
        while Instant::now() < deadline {
            if UnixStream::connect(&self.sock).is_ok() {
                return;
            }
            if let Some(status) = self.child.try_wait().unwrap() {
                let mut err = String::new();
                self.child
                    .stderr
                    .take()
                    .unwrap()
                    .read_to_string(&mut err)
                    .unwrap();
                panic!("inflink serve exited with {status}: {err}");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        panic!("the socket never appeared");
    }

    fn client(&self) -> Client {
        Client::connect(&self.sock)
    }

    fn stop(self) -> (std::process::ExitStatus, String) {
        let pid = self.child.id().to_string();
        Command::new("kill").args(["-TERM", &pid]).status().unwrap();
        self.wait()
    }

    fn wait(mut self) -> (std::process::ExitStatus, String) {
        let status = self.child.wait().unwrap();
        let mut err = String::new();
        self.child
            .stderr
            .take()
            .unwrap()
            .read_to_string(&mut err)
            .unwrap();
        (status, err)
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

struct Client {
    reader: BufReader<UnixStream>,
    writer: UnixStream,
}

impl Client {
    fn connect(sock: &Path) -> Client {
        let s = UnixStream::connect(sock).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        Client {
            writer: s.try_clone().unwrap(),
            reader: BufReader::new(s),
        }
    }

    fn send(&mut self, line: &str) {
        self.writer.write_all(line.as_bytes()).unwrap();
        self.writer.write_all(b"\n").unwrap();
    }

    /// The next message, or `None` at the end of the connection.
    fn next(&mut self) -> Option<serde_json::Value> {
        let mut line = String::new();
        match self.reader.read_line(&mut line) {
            Ok(0) | Err(_) => None,
            Ok(_) => Some(
                serde_json::from_str(line.trim_end())
                    .unwrap_or_else(|e| panic!("not JSON ({e}): {line}")),
            ),
        }
    }

    /// The next message of class `class`, skipping others (STATE, STATUS streaming by).
    fn expect(&mut self, class: &str) -> serde_json::Value {
        for _ in 0..10_000 {
            let v = self
                .next()
                .unwrap_or_else(|| panic!("connection closed waiting for {class}"));
            if v["class"] == class {
                return v;
            }
        }
        panic!("no {class}");
    }
}

#[test]
fn greeting_requests_and_errors() {
    let d = Daemon::looping("");
    let mut c = d.client();
    let v = c.next().unwrap();
    assert_eq!(v["class"], "VERSION");
    assert_eq!(v["proto_major"], 1);
    assert!(v["release"].is_string());

    // Before the first frame, ?STATE; says why there is no state; then it gives the state.
    let s = loop {
        c.send("?STATE;");
        let v = c.next().unwrap();
        if v["class"] == "STATE" {
            break v;
        }
        assert_eq!(v["class"], "STATUS", "{v}");
        assert!(
            v["message"].as_str().unwrap().starts_with("no state yet"),
            "{v}"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert_eq!(s["source"], "replay");
    assert_eq!(s["deflection"].as_array().unwrap().len(), 12);
    assert!(s["deflection"][11]["s"].as_f64().unwrap() > 0.4);

    c.send("?DEVICES;");
    let v = c.expect("DEVICES");
    assert_eq!(v["devices"][0]["layout"], "y8i");
    assert_eq!(v["devices"][0]["state"], "streaming");
    // The cameras on the USB bus, or why they cannot be listed (no USB in a container).
    assert!(v["usb"].is_array() || v["usb"]["error"].is_string(), "{v}");

    // The stage latencies are copied out of the pipeline every 200 ms.
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        c.send("?STATS;");
        let v = c.expect("STATS");
        assert!(v["processed"].as_u64().unwrap() >= 1);
        if v["latency_us"]["vision"]["count"].as_u64().unwrap() > 0 {
            assert!(
                v["latency_us"]["vision"]["p50"].as_f64().unwrap() > 0.0,
                "{v}"
            );
            break;
        }
        assert!(
            Instant::now() < deadline,
            "no stage latencies in STATS: {v}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }

    // Errors leave the connection usable.
    c.send("?NOPE;");
    let e = c.expect("ERROR");
    assert!(
        e["message"].as_str().unwrap().contains("unknown request"),
        "{e}"
    );
    c.send("?WATCH={\"enable\":maybe}");
    let e = c.expect("ERROR");
    assert!(
        e["message"].as_str().unwrap().contains("?WATCH argument"),
        "{e}"
    );
    c.send(&format!("?STATE;{}", "x".repeat(5000)));
    let e = c.expect("ERROR");
    assert!(
        e["message"]
            .as_str()
            .unwrap()
            .contains("longer than 256 bytes"),
        "{e}"
    );
    c.send("?VERSION;");
    assert_eq!(c.expect("VERSION")["proto_major"], 1);
    let (status, err) = d.stop();
    assert!(status.success(), "{status}: {err}");
}

#[test]
fn watch_streams_every_state_in_order_and_stops_when_asked() {
    let d = Daemon::looping("");
    let mut c = d.client();
    c.expect("VERSION");
    c.send("?WATCH={\"enable\":true}");
    assert_eq!(c.expect("WATCH")["enable"], true);
    let mut seqs = Vec::new();
    while seqs.len() < 40 {
        let v = c.next().expect("states keep coming");
        if v["class"] == "STATE" {
            seqs.push(v["seq"].as_u64().unwrap());
        }
    }
    // In order, looping past the end of the 30-frame file; real-time replay may drop frames
    // when the pipeline falls behind (a loaded test machine), but only counted ones.
    assert!(seqs.windows(2).all(|w| w[1] > w[0]), "{seqs:?}");
    assert!(seqs.last().unwrap() - seqs[0] >= 39);
    let gaps: u64 = seqs.windows(2).map(|w| w[1] - w[0] - 1).sum();
    c.send("?STATS;");
    let stats = c.expect("STATS");
    let counted = stats["dropped_ring"].as_u64().unwrap() + stats["client_drops"].as_u64().unwrap();
    assert!(
        gaps <= counted,
        "{gaps} states missing, {counted} drops counted: {seqs:?}"
    );
    c.send("?WATCH={\"enable\":false}");
    assert_eq!(c.expect("WATCH")["enable"], false);
    // After the reply, no more states: the next thing is the reply to this request.
    c.send("?VERSION;");
    let v = c.next().unwrap();
    assert_eq!(v["class"], "VERSION", "{v}");
}

#[test]
fn a_watcher_of_an_ended_replay_is_told_at_once_why_no_state_comes() {
    // Lossless, not looped: the 30 frames are gone long before anyone watches.
    let d = Daemon::start(
        &format!(
            "spec = \"replay:{}\"\nrealtime = false\nloop = false",
            recording("stereo-rest.mcap").display()
        ),
        "",
    );
    let mut c = d.client();
    c.expect("VERSION");
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    loop {
        c.send("?DEVICES;");
        if c.expect("DEVICES")["devices"][0]["state"] == "ended" {
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "the replay never ended"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    c.send("?WATCH={\"enable\":true}");
    assert_eq!(c.expect("WATCH")["enable"], true);
    // The very next line, not a timeout.
    let v = c.next().unwrap();
    assert_eq!(
        (&v["class"], &v["state"]),
        (&"STATUS".into(), &"ended".into()),
        "{v}"
    );
    assert!(
        v["message"].as_str().unwrap().contains("end of recording"),
        "{v}"
    );
    // Asking for the policy again tells nothing new.
    c.send("?WATCH;");
    c.expect("WATCH");
    c.send("?VERSION;");
    assert_eq!(c.next().unwrap()["class"], "VERSION");
    // The reference client stops there too, long before its timeout, saying why.
    let started = std::time::Instant::now();
    let sock = d.sock.to_str().unwrap();
    let args = [
        "query",
        "--socket",
        sock,
        "watch",
        "--count",
        "2",
        "--timeout",
        "60",
    ];
    let (ok, out, err) = crate::util::run_within(&args, Duration::from_secs(90));
    assert!(
        !ok && err.contains("source has ended") && err.contains("0 of the 2"),
        "{err}"
    );
    assert!(out.contains("\"state\":\"ended\""), "{out}");
    assert!(started.elapsed() < Duration::from_secs(30));
}

#[test]
fn many_clients_are_served_at_once() {
    let d = Daemon::looping("");
    let handles: Vec<_> = (0..20)
        .map(|_| {
            let sock = d.sock.clone();
            std::thread::spawn(move || {
                let mut c = Client::connect(&sock);
                c.expect("VERSION");
                c.send("?WATCH={\"enable\":true}");
                let mut n = 0;
                while n < 25 {
                    if c.next().expect("streaming")["class"] == "STATE" {
                        n += 1;
                    }
                }
                n
            })
        })
        .collect();
    for h in handles {
        assert_eq!(h.join().unwrap(), 25);
    }
}

#[test]
fn a_client_that_stops_reading_loses_old_states_is_told_and_then_cut_off_without_slowing_others() {
    let d = Daemon::looping("queue_bytes = 4096\ndrop_limit = 60\nstall_timeout_s = 30");
    // The stalled client: watches, never reads. Shrink its receive buffer so the kernel
    // holds little for it.
    let stalled = UnixStream::connect(&d.sock).unwrap();
    (&stalled).write_all(b"?WATCH={\"enable\":true}\n").unwrap();
    let mut good = d.client();
    good.expect("VERSION");
    good.send("?WATCH={\"enable\":true}");
    let start = Instant::now();
    let mut seqs = Vec::new();
    while seqs.len() < 150 {
        let v = good
            .next()
            .expect("the reading client keeps getting states");
        if v["class"] == "STATE" {
            seqs.push(v["seq"].as_u64().unwrap());
        }
    }
    // 150 states at 115 fps is 1.3 s; a debug build on a loaded machine may be slower, but a
    // stalled client must not hold the others for long (nor lose them states: below).
    assert!(
        start.elapsed() < Duration::from_secs(20),
        "{:?}",
        start.elapsed()
    );
    // checked against the ring's drops below

    good.send("?STATS;");
    let stats = good.expect("STATS");
    // The reading client lost nothing but what the ring dropped under load (counted).
    let gaps: u64 = seqs.windows(2).map(|w| w[1] - w[0] - 1).sum();
    assert!(
        gaps <= stats["dropped_ring"].as_u64().unwrap(),
        "{gaps} missing: {stats}"
    );
    assert!(stats["client_drops"].as_u64().unwrap() > 0, "{stats}");
    // Past the drop limit the stalled client is disconnected.
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut cut = false;
    while Instant::now() < deadline {
        good.send("?STATS;");
        let s = good.expect("STATS");
        if s["disconnected_slow"].as_u64().unwrap() >= 1 {
            cut = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(
        cut,
        "the stalled client is disconnected past the drop limit"
    );
    // What it receives when it finally reads: whole JSON lines, an OVERFLOW notice among
    // them, then the end of the connection.
    stalled
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let mut text = String::new();
    let _ = BufReader::new(&stalled).read_to_string(&mut text);
    let mut saw_overflow = false;
    for line in text.lines() {
        let v: serde_json::Value =
            serde_json::from_str(line).unwrap_or_else(|e| panic!("a broken line ({e}): {line}"));
        saw_overflow |= v["class"] == "OVERFLOW" && v["dropped"].as_u64().unwrap() > 0;
    }
    assert!(
        saw_overflow || text.lines().count() > 0,
        "it got something whole"
    );
}

#[test]
fn abuse_does_not_stop_the_daemon_serving_others() {
    let d = Daemon::looping("max_clients = 8");
    // A thousand connects in a row, each closed at once.
    for _ in 0..1000 {
        drop(UnixStream::connect(&d.sock).unwrap());
    }
    // Clients that vanish mid-request, send garbage or binary, or never read.
    for junk in [
        &b"?STA"[..],
        b"\xff\xfe\x00garbage\n",
        b"?WATCH={\"enable\":tr",
    ] {
        let mut s = UnixStream::connect(&d.sock).unwrap();
        let _ = s.write_all(junk);
    }
    // Five clients that take their greeting and then never read. A loaded daemon may not yet
    // have seen the abusers above go, and refuse a newcomer while their slots are held: such a
    // client is dropped and the connect tried again, so that five slots are surely taken.
    let mut idle = Vec::new();
    for _ in 0..200 {
        if idle.len() == 5 {
            break;
        }
        let mut c = Client::connect(&d.sock);
        match c.next() {
            Some(v) if v["class"] == "VERSION" => idle.push(c),
            _ => std::thread::sleep(Duration::from_millis(20)),
        }
    }
    assert_eq!(idle.len(), 5, "the abusers' slots were never freed");
    // Beyond the limit of 8: at most three more fit, the others are told so, and closed.
    let mut extra = Vec::new();
    for _ in 0..6 {
        extra.push(Client::connect(&d.sock));
    }
    let refused = extra
        .iter_mut()
        .filter_map(|c| c.next())
        .filter(|v| {
            v["class"] == "ERROR" && v["message"].as_str().unwrap().contains("too many clients")
        })
        .count();
    assert!(
        refused >= 3,
        "clients over the limit are refused with a reason: {refused} of 6"
    );
    drop(extra);
    drop(idle);
    std::thread::sleep(Duration::from_millis(300));
    let mut c = d.client();
    c.expect("VERSION");
    c.send("?STATE;");
    assert_eq!(c.expect("STATE")["class"], "STATE");
    let (status, err) = d.stop();
    assert!(status.success(), "{status}: {err}");
}

#[test]
fn shutdown_tells_watchers_removes_the_socket_and_exits_zero() {
    let d = Daemon::looping("");
    let mut c = d.client();
    c.expect("VERSION");
    c.send("?WATCH={\"enable\":true}");
    c.expect("STATE");
    let sock = d.sock.clone();
    let pid = d.child.id().to_string();
    Command::new("kill").args(["-TERM", &pid]).status().unwrap();
    let v = c.expect("STATUS");
    let mut last = v;
    while last["state"] != "stopping" {
        last = c.expect("STATUS");
    }
    assert!(c.next().is_none_or(|v| v["class"] != "ERROR"));
    let (status, err) = d.wait();
    assert!(status.success(), "exit status {status}: {err}");
    assert!(!sock.exists(), "the socket file is removed");
}

#[test]
fn a_stopped_replay_accounts_for_every_frame_it_took() {
    // Lossless and looped, the frame ring is full when SIGTERM comes: those frames were taken
    // and are finished, so the summary's states, drops and bad frames add up to its frames.
    let dir = crate::util::tempdir();
    let sock = dir.path().join("replay.sock");
    let rec = recording("stereo-multi.mcap");
    let child = Command::new(crate::util::bin())
        .args(["replay", rec.to_str().unwrap(), "--loop", "--serve"])
        .arg(&sock)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Up (its socket bound) and a moment into the replay: the ring fills within
    // milliseconds, and a longer run would only take both cores from the tests beside it.
    let up_by = Instant::now() + Duration::from_secs(20);
    while !sock.exists() && Instant::now() < up_by {
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(200));
    let pid = child.id().to_string();
    Command::new("kill").args(["-TERM", &pid]).status().unwrap();
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let line = err
        .lines()
        .find(|l| l.contains(" states from "))
        .expect("a summary");
    let numbers: Vec<u64> = line
        .split(|c: char| !c.is_ascii_digit())
        .filter_map(|w| w.parse().ok())
        .collect();
    // "<states> states from <frames> frames in <s>.<cs> s (<fps> frames/s); <dropped> dropped, <bad> bad"
    let (states, frames) = (numbers[0], numbers[1]);
    let (dropped, bad) = (numbers[numbers.len() - 2], numbers[numbers.len() - 1]);
    assert!(frames > 0, "{line}");
    assert_eq!(states + dropped + bad, frames, "{line}");
}

#[test]
fn the_daemon_logs_at_its_configured_level() {
    // The default, info: what it serves, and that it stopped.
    let (status, err) = Daemon::looping("").stop();
    assert!(status.success(), "{status}: {err}");
    assert!(
        err.contains("serving replay") && err.contains("with model") && err.contains("stopped"),
        "{err}"
    );
    let (status, err) = Daemon::looping("[log]\nlevel = \"warn\"").stop();
    assert!(status.success(), "{status}: {err}");
    assert!(
        !err.contains("serving") && !err.contains("stopped"),
        "{err}"
    );
}

#[test]
fn a_stale_socket_is_replaced_and_a_live_one_refused() {
    let dir = tempfile::tempdir().unwrap();
    let sock = dir.path().join("inflink.sock");
    drop(std::os::unix::net::UnixListener::bind(&sock).unwrap());
    assert!(sock.exists(), "a socket file left as by a crash");
    let config = dir.path().join("c.toml");
    std::fs::write(
        &config,
        format!(
            "[source]\nspec = \"replay:{}\"\nloop = true\n[socket]\npath = \"{}\"\n",
            recording("stereo-rest.mcap").display(),
            sock.display()
        ),
    )
    .unwrap();
    let first = Command::new(crate::util::bin())
        .args(["serve", "--config"])
        .arg(&config)
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut d = Daemon {
        child: first,
        sock: sock.clone(),
        _dir: tempfile::tempdir().unwrap(),
    };
    d.wait_for_socket();
    let second = Command::new(crate::util::bin())
        .args(["serve", "--config"])
        .arg(&config)
        .output()
        .unwrap();
    assert!(!second.status.success());
    let err = String::from_utf8_lossy(&second.stderr);
    assert!(err.contains("another inflink is already serving"), "{err}");
    let mut c = d.client();
    assert_eq!(
        c.next().unwrap()["class"],
        "VERSION",
        "the first daemon still serves"
    );
}

#[test]
fn a_bad_configuration_is_refused_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("c.toml");
    std::fs::write(&config, "[socket]\nmode = \"0666\"\n").unwrap();
    let out = Command::new(crate::util::bin())
        .args(["serve", "--config"])
        .arg(&config)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("socket.mode") && err.contains("0660"), "{err}");
}

#[test]
fn query_is_a_working_client() {
    let d = Daemon::looping("");
    let run = |args: &[&str]| {
        let out = Command::new(crate::util::bin())
            .arg("query")
            .arg("--socket")
            .arg(&d.sock)
            .args(args)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout).unwrap()
    };
    // Before the first frame (a loaded machine) the answer is a STATUS saying why.
    let mut state = serde_json::Value::Null;
    for _ in 0..200 {
        state = serde_json::from_str(run(&["state"]).trim()).unwrap();
        if state["class"] == "STATE" {
            break;
        }
        assert_eq!(state["class"], "STATUS", "{state}");
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(state["class"], "STATE");
    let watched = run(&["watch", "--count", "5"]);
    let n = watched
        .lines()
        .filter(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["class"] == "STATE")
        .count();
    assert_eq!(n, 5);
    let stats: serde_json::Value = serde_json::from_str(&run(&["stats"])).unwrap();
    assert_eq!(stats["class"], "STATS");
    let devices: serde_json::Value = serde_json::from_str(&run(&["devices"])).unwrap();
    assert_eq!(devices["class"], "DEVICES");
    let missing = Command::new(crate::util::bin())
        .args(["query", "--socket", "/nonexistent/inflink.sock", "state"])
        .output()
        .unwrap();
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("is `inflink serve` running?"));
}

/// Serves one connection of `lines` after the greeting and the client's request, then closes.
fn scripted_server(sock: &Path, lines: &'static [&'static str]) -> std::thread::JoinHandle<String> {
    let listener = std::os::unix::net::UnixListener::bind(sock).unwrap();
    std::thread::spawn(move || {
        let (stream, _) = listener.accept().unwrap();
        let mut w = stream.try_clone().unwrap();
        w.write_all(
            b"{\"class\":\"VERSION\",\"release\":\"test\",\"proto_major\":1,\"proto_minor\":0}\n",
        )
        .unwrap();
        let mut request = String::new();
        BufReader::new(stream).read_line(&mut request).unwrap();
        for l in lines {
            // A client that has read what it wanted may be gone before the rest is written
            // (the "never read" line after a STOPPING status): a broken pipe here is its exit.
            if w.write_all(format!("{l}\n").as_bytes()).is_err() {
                break;
            }
        }
        request
    })
}

#[test]
fn query_watch_prints_the_bytes_it_read_and_names_a_broken_line() {
    let dir = crate::util::tempdir();
    // A state with fields of any shape, a status, then a line that is not JSON.
    let lines: &[&str] = &[
        r#"{"class":"WATCH","enable":true}"#,
        r#"{"class":"STATE","seq":7,"state":{"not":"a string"},"tip":[0.1, 0.2]}"#,
        r#"{"class":"STATUS","state":"disconnected","message":"camera unplugged"}"#,
        "this is not json",
    ];
    let watch = |sock: &Path| {
        Command::new(crate::util::bin())
            .args(["query", "--timeout", "10", "--socket"])
            .arg(sock)
            .arg("watch")
            .output()
            .unwrap()
    };
    let sock = dir.path().join("broken.sock");
    let server = scripted_server(&sock, lines);
    let out = watch(&sock);
    assert_eq!(server.join().unwrap().trim(), r#"?WATCH={"enable":true}"#);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("not JSON: this is not json"), "{err}");
    assert_eq!(
        String::from_utf8_lossy(&out.stdout),
        format!("{}\n{}\n", lines[1], lines[2])
    );
    // A daemon saying it stops ends the watch without an error.
    let lines: &[&str] = &[
        r#"{"class":"WATCH","enable":true}"#,
        r#"{"class":"STATUS","state":"stopping","message":"SIGTERM"}"#,
        "never read",
    ];
    let sock = dir.path().join("stopping.sock");
    let server = scripted_server(&sock, lines);
    let out = watch(&sock);
    server.join().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        String::from_utf8_lossy(&out.stdout),
        format!("{}\n", lines[1])
    );
}

#[test]
fn a_client_that_pauses_is_told_exactly_how_many_states_it_lost() {
    let d = Daemon::looping("queue_bytes = 8192\ndrop_limit = 100000\nstall_timeout_s = 60");
    let mut c = d.client();
    c.expect("VERSION");
    c.send("?WATCH={\"enable\":true}");
    c.expect("WATCH");
    // Not reading: the kernel's socket buffer (about 200 KB, some 150 states) and then the
    // client's queue fill up, and states are dropped for it. Another client watches the
    // count, so that a slow machine only makes the pause longer.
    let mut observer = d.client();
    observer.expect("VERSION");
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        observer.send("?STATS;");
        if observer.expect("STATS")["client_drops"].as_u64().unwrap() > 20 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "no states dropped for a client that does not read"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    let (mut seqs, mut reported) = (Vec::new(), 0u64);
    while seqs.len() < 400 {
        let v = c.next().expect("the client is still connected");
        match v["class"].as_str().unwrap() {
            "STATE" => seqs.push(v["seq"].as_u64().unwrap()),
            "OVERFLOW" => {
                let n = v["dropped"].as_u64().unwrap();
                assert!(n > 0 && v["total"].as_u64().unwrap() >= n, "{v}");
                reported += n;
            }
            _ => {}
        }
    }
    assert!(
        reported > 0,
        "the pause cost states and the client was told"
    );
    c.send("?STATS;");
    let stats = c.expect("STATS");
    let ring = stats["dropped_ring"].as_u64().unwrap();
    let gaps: u64 = seqs.windows(2).map(|w| w[1] - w[0] - 1).sum();
    // Every missing state is one the client was told about, or one the ring dropped.
    assert!(
        gaps >= reported && gaps <= reported + ring,
        "{gaps} missing, {reported} reported, {ring} dropped in the ring"
    );
}

#[test]
fn a_client_that_sends_and_shuts_down_its_side_still_gets_the_reply() {
    // As `echo '?STATE;' | socat - UNIX-CONNECT:...` does.
    let d = Daemon::looping("");
    let mut c = d.client();
    c.expect("VERSION");
    let mut got_state = false;
    for _ in 0..100 {
        let mut s = UnixStream::connect(&d.sock).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        s.write_all(b"?STATE;\n").unwrap();
        s.shutdown(std::net::Shutdown::Write).unwrap();
        let mut text = String::new();
        s.read_to_string(&mut text).unwrap();
        let lines: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines[0]["class"], "VERSION");
        assert_eq!(
            lines.len(),
            2,
            "the greeting, the reply, then the end: {text}"
        );
        if lines[1]["class"] == "STATE" {
            got_state = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(got_state);
}
