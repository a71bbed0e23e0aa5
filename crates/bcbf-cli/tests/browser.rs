//! The HTML report in a real browser: Debian's Chromium, headless, driven through the Chrome
//! DevTools Protocol over a pipe (`--remote-debugging-pipe`: JSON messages on the browser's file
//! descriptors 3 and 4, no network, no WebDriver server). The test runs `bcbf run` on the paper
//! scenario, opens its `report.html` from disk and checks that the page loads with no console
//! errors, that moving the time slider with the keyboard moves the robot, that a click on the play
//! button advances time, and that a screenshot of the page is not blank; then the same of a small
//! sweep's `sweep.html`. Keys and clicks are the browser's own input events
//! (`Input.dispatchKeyEvent`, `Input.dispatchMouseEvent`), as a person's would be.
//!
//! When chromium is not installed the test fails if the environment variable `CI` is set (CI
//! installs it, see `.ci/run`); otherwise it is skipped, visibly: it writes
//! `skipped: the browser test (...)` to the test run's stderr, which `cargo test` shows even for a
//! passing test, and appends the line to `skipped-tests.txt` in Cargo's temporary directory for
//! integration tests (`target/tmp/`), from which `.ci/run` prints a summary.
//!
//! The pipe is set up with Linux's `pipe2` and `dup2`, so the test is built on Linux only.
#![cfg(target_os = "linux")]

use base64::Engine;
use serde_json::{json, Value};
use std::fs::File;
use std::io::{Read, Write};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

/// How long one DevTools call, or a page's load, may take.
const LIMIT: Duration = Duration::from_secs(30);

/// An executable on `PATH` (or at one of Debian's paths).
fn find(names: &[&str]) -> Option<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .chain([
            PathBuf::from("/usr/bin"),
            PathBuf::from("/usr/lib/chromium"),
        ])
        .flat_map(|dir| names.iter().map(move |n| dir.join(n)))
        .find(|p| p.is_file())
}

/// Reports a skipped test where a person and `.ci/run` see it. `println!` and `eprintln!` are
/// captured by the test harness and shown only for a failing test, so the line goes to the
/// process's stderr directly, and to `skipped-tests.txt` for the summary of `.ci/run`.
fn skip(why: &str) {
    use std::io::Write;
    let line = format!("skipped: the browser test ({why})");
    let _ = writeln!(std::io::stderr(), "{line}");
    let record = Path::new(env!("CARGO_TARGET_TMPDIR")).join("skipped-tests.txt");
    let appended = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&record)
        .and_then(|mut f| writeln!(f, "{line}"));
    if let Err(e) = appended {
        let _ = writeln!(
            std::io::stderr(),
            "cannot record the skip in {}: {e}",
            record.display()
        );
    }
}

/// A pipe (close-on-exec): its read end and its write end.
fn pipe() -> Result<(OwnedFd, OwnedFd), String> {
    let mut fds = [0; 2];
    // SAFETY: pipe2 writes two new descriptors into `fds`, which this process then owns.
    if unsafe { libc::pipe2(fds.as_mut_ptr(), libc::O_CLOEXEC) } != 0 {
        return Err(format!("pipe2: {}", std::io::Error::last_os_error()));
    }
    // SAFETY: both are fresh descriptors owned by nobody else.
    Ok(unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) })
}

/// A pipe's end moved to a descriptor of 10 or more (close-on-exec), so that placing the child's
/// ends on 3 and 4 cannot overwrite one with the other.
fn high(fd: OwnedFd) -> OwnedFd {
    // SAFETY: fcntl on a descriptor this process owns; the result is a new descriptor it owns.
    let dup = unsafe { libc::fcntl(fd.as_raw_fd(), libc::F_DUPFD_CLOEXEC, 10) };
    assert!(
        dup >= 10,
        "fcntl(F_DUPFD_CLOEXEC): {}",
        std::io::Error::last_os_error()
    );
    // SAFETY: `dup` is a fresh descriptor owned by nobody else.
    unsafe { OwnedFd::from_raw_fd(dup) }
}

/// Headless Chromium and one page of it, driven over the DevTools pipe. Closes the browser when
/// dropped, however the test ends.
struct Browser {
    child: Child,
    commands: File,
    messages: Receiver<Value>,
    next_id: u64,
    session: Option<String>,
    /// Console errors and uncaught exceptions seen so far.
    errors: Vec<String>,
}

impl Browser {
    fn launch(chromium: &Path, profile: &Path) -> Result<Browser, String> {
        let (to_browser, commands) = pipe()?;
        let (replies, from_browser) = pipe()?;
        let (child_in, child_out) = (high(to_browser), high(from_browser));
        let replies = File::from(replies);
        let (fd_in, fd_out) = (child_in.as_raw_fd(), child_out.as_raw_fd());
        let mut command = Command::new(chromium);
        command
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-quic",
                "--no-first-run",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--disable-dev-shm-usage",
                "--window-size=1280,1400",
                "--remote-debugging-pipe",
            ])
            .arg(format!("--user-data-dir={}", profile.display()))
            .arg("about:blank")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null());
        // SAFETY: only async-signal-safe calls (dup2) between fork and exec.
        unsafe {
            command.pre_exec(move || {
                if libc::dup2(fd_in, 3) < 0 || libc::dup2(fd_out, 4) < 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        let child = command
            .spawn()
            .map_err(|e| format!("chromium does not start: {e}"))?;
        drop((child_in, child_out));
        let (send, messages) = mpsc::channel();
        std::thread::spawn(move || {
            let mut replies = replies;
            let mut pending = Vec::new();
            let mut chunk = [0u8; 65536];
            while let Ok(n) = replies.read(&mut chunk) {
                if n == 0 {
                    break;
                }
                pending.extend_from_slice(&chunk[..n]);
                while let Some(end) = pending.iter().position(|&b| b == 0) {
                    let message: Vec<u8> = pending.drain(..=end).collect();
                    if let Ok(value) = serde_json::from_slice(&message[..end]) {
                        if send.send(value).is_err() {
                            return;
                        }
                    }
                }
            }
        });
        let mut browser = Browser {
            child,
            commands: File::from(commands),
            messages,
            next_id: 0,
            session: None,
            errors: Vec::new(),
        };
        let target = browser.call("Target.createTarget", json!({"url": "about:blank"}))?;
        let target = target["targetId"].clone();
        let attached = browser.call(
            "Target.attachToTarget",
            json!({"targetId": target, "flatten": true}),
        )?;
        browser.session = attached["sessionId"].as_str().map(String::from);
        for domain in ["Runtime.enable", "Log.enable", "Page.enable"] {
            browser.call(domain, json!({}))?;
        }
        Ok(browser)
    }

    /// The next message within the time left before `deadline`.
    fn next_message(&mut self, deadline: Instant, waiting_for: &str) -> Result<Value, String> {
        let left = deadline.saturating_duration_since(Instant::now());
        let message = match self.messages.recv_timeout(left) {
            Ok(m) => m,
            Err(RecvTimeoutError::Timeout) => {
                return Err(format!(
                    "no answer from chromium within {LIMIT:?} to {waiting_for}"
                ))
            }
            Err(RecvTimeoutError::Disconnected) => {
                return Err(format!(
                    "chromium closed its pipe while waiting for {waiting_for}"
                ))
            }
        };
        self.note_errors(&message);
        Ok(message)
    }

    /// Keeps the console errors and uncaught exceptions an event reports.
    fn note_errors(&mut self, message: &Value) {
        let params = &message["params"];
        match message["method"].as_str() {
            Some("Runtime.exceptionThrown") => self.errors.push(format!(
                "uncaught exception: {}",
                params["exceptionDetails"]
            )),
            Some("Runtime.consoleAPICalled") if params["type"] == "error" => self
                .errors
                .push(format!("console.error: {}", params["args"])),
            Some("Log.entryAdded") if params["entry"]["level"] == "error" => {
                self.errors.push(format!("log: {}", params["entry"]))
            }
            _ => {}
        }
    }

    /// One DevTools command on the page (or the browser before a page is attached); its result.
    fn call(&mut self, method: &str, params: Value) -> Result<Value, String> {
        self.next_id += 1;
        let id = self.next_id;
        let mut message = json!({"id": id, "method": method, "params": params});
        if let Some(session) = &self.session {
            message["sessionId"] = json!(session);
        }
        let mut bytes = message.to_string().into_bytes();
        bytes.push(0);
        self.commands
            .write_all(&bytes)
            .map_err(|e| format!("{method}: cannot write to chromium: {e}"))?;
        let deadline = Instant::now() + LIMIT;
        loop {
            let reply = self.next_message(deadline, method)?;
            if reply["id"] == id {
                if let Some(error) = reply.get("error") {
                    return Err(format!("{method}: {error}"));
                }
                return Ok(reply["result"].clone());
            }
        }
    }

    /// Opens `url` and waits for its load event.
    fn goto(&mut self, url: &str) -> Result<(), String> {
        let navigated = self.call("Page.navigate", json!({"url": url}))?;
        if let Some(error) = navigated["errorText"].as_str().filter(|e| !e.is_empty()) {
            return Err(format!("{url} did not load: {error}"));
        }
        let deadline = Instant::now() + LIMIT;
        loop {
            let message = self.next_message(deadline, &format!("the load of {url}"))?;
            if message["method"] == "Page.loadEventFired" {
                return Ok(());
            }
        }
    }

    /// The value of a JavaScript expression in the page.
    fn evaluate(&mut self, expression: &str) -> Result<Value, String> {
        let result = self.call(
            "Runtime.evaluate",
            json!({"expression": expression, "returnByValue": true}),
        )?;
        if let Some(exception) = result.get("exceptionDetails") {
            return Err(format!("`{expression}` threw: {exception}"));
        }
        Ok(result["result"]["value"].clone())
    }

    /// A key pressed and released on the focused element (`key` as in `KeyboardEvent.key`).
    fn press(&mut self, key: &str, key_code: u32) -> Result<(), String> {
        for kind in ["rawKeyDown", "keyUp"] {
            self.call(
                "Input.dispatchKeyEvent",
                json!({"type": kind, "key": key, "code": key,
                       "windowsVirtualKeyCode": key_code, "nativeVirtualKeyCode": key_code}),
            )?;
        }
        Ok(())
    }

    /// The centre of the element with this id in the viewport, `[x, y]` (`null` without one).
    fn centre(&mut self, id: &str) -> Result<Value, String> {
        self.evaluate(&format!(
            "(() => {{ const e = document.getElementById('{id}'); if (!e) return null; \
             const r = e.getBoundingClientRect(); return [r.x + r.width / 2, r.y + r.height / 2]; }})()"
        ))
    }

    /// A left click at the centre of the element with this id, scrolled into view first.
    fn click(&mut self, id: &str) -> Result<(), String> {
        self.evaluate(&format!(
            "document.getElementById('{id}')?.scrollIntoView({{block: 'center'}})"
        ))?;
        let centre = self.centre(id)?;
        let (Some(x), Some(y)) = (centre[0].as_f64(), centre[1].as_f64()) else {
            return Err(format!("no #{id} to click"));
        };
        for kind in ["mouseMoved", "mousePressed", "mouseReleased"] {
            self.call(
                "Input.dispatchMouseEvent",
                json!({"type": kind, "x": x, "y": y, "button": "left", "clickCount": 1}),
            )?;
        }
        Ok(())
    }

    /// Opens the page at `path` and checks that its title names it and that it loaded without
    /// console errors.
    fn open(&mut self, path: &Path, title: &str) -> Checked {
        self.goto(&format!("file://{}", path.display()))?;
        let shown = self.evaluate("document.title")?;
        if !shown.as_str().unwrap_or_default().contains(title) {
            return Err(format!("unexpected page title {shown}, expected {title:?}"));
        }
        self.no_errors("on load")
    }

    /// No console errors or uncaught exceptions since the last check (`when` names the moment).
    fn no_errors(&mut self, when: &str) -> Checked {
        let errors = self.take_errors();
        if errors.is_empty() {
            Ok(())
        } else {
            Err(format!("console errors {when}: {errors:?}"))
        }
    }

    /// A PNG of the page's viewport.
    fn screenshot(&mut self) -> Result<Vec<u8>, String> {
        let shot = self.call("Page.captureScreenshot", json!({"format": "png"}))?;
        base64::engine::general_purpose::STANDARD
            .decode(shot["data"].as_str().unwrap_or_default())
            .map_err(|e| format!("screenshot: {e}"))
    }

    /// The console errors since the last call.
    fn take_errors(&mut self) -> Vec<String> {
        while let Ok(message) = self.messages.try_recv() {
            self.note_errors(&message);
        }
        std::mem::take(&mut self.errors)
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        self.session = None;
        let _ = self.call("Browser.close", json!({}));
        let deadline = Instant::now() + Duration::from_secs(5);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The report of a paper run, produced by the binary.
fn paper_report() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("bcbf-browser-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    let o = Command::new(env!("CARGO_BIN_EXE_bcbf"))
        .args(["run", "--quiet", "--out"])
        .arg(&dir)
        .output()
        .expect("the binary runs");
    assert_eq!(
        o.status.code(),
        Some(0),
        "stderr: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let report = dir.join("report.html");
    assert!(report.is_file(), "bcbf run wrote no report.html");
    report
}

#[test]
fn report_loads_animates_and_renders_in_chromium() {
    let Some(chromium) = find(&["chromium", "chromium-browser"]) else {
        if std::env::var_os("CI").is_some() {
            panic!(
                "chromium is not installed, and CI is set: the browser test must run in CI \
                 (.ci/run installs the Debian package chromium)"
            );
        }
        skip("chromium is not installed; install Debian's chromium to run it");
        return;
    };
    let report = paper_report();
    let sweep = small_sweep(&report);
    let profile = report.with_file_name("chromium-profile");
    let mut browser = Browser::launch(&chromium, &profile).unwrap_or_else(|e| panic!("{e}"));
    let mut result = scenario(&mut browser, &report);
    if result.is_ok() {
        result = sweep_page(&mut browser, &sweep);
    }
    drop(browser);
    if let Err(e) = result {
        panic!("{e}");
    }
}

type Checked = Result<(), String>;

fn scenario(browser: &mut Browser, report: &Path) -> Checked {
    // The page loaded without errors in the console.
    browser.open(report, "bcbf report")?;
    let robot = |b: &mut Browser| b.centre("robot");
    let text_of = |b: &mut Browser, id: &str| {
        b.evaluate(&format!(
            "(() => {{ const e = document.getElementById('{id}'); return e ? e.textContent : null; }})()"
        ))
        .and_then(|v| v.as_str().map(String::from).ok_or(format!("no #{id}")))
    };
    let before = robot(browser)?;
    let label_before = text_of(browser, "time-label")?;
    // Move the slider with the keyboard, as a person would: End jumps to the last step.
    if browser.evaluate(
        "(() => { const s = document.getElementById('time-slider'); if (!s) return false; \
         s.focus(); return document.activeElement === s; })()",
    )? != json!(true)
    {
        return Err("no #time-slider to focus".into());
    }
    browser.press("End", 35)?;
    let after = robot(browser)?;
    let moved = distance(&before, &after);
    if moved.is_nan() || moved <= 50.0 {
        return Err(format!(
            "the robot did not move with the slider: {before} → {after}"
        ));
    }
    let label_after = text_of(browser, "time-label")?;
    if label_after == label_before || !label_after.contains("6.000") {
        return Err(format!("time label {label_before:?} → {label_after:?}"));
    }
    // Back to the start with Home, then play for a moment: time advances by itself.
    browser.press("Home", 36)?;
    let home = robot(browser)?;
    if distance(&home, &before) > 1.0 {
        return Err(format!(
            "Home did not return the robot to the start: {home} vs {before}"
        ));
    }
    browser.click("play")?;
    std::thread::sleep(Duration::from_millis(700));
    let value = browser.evaluate("document.getElementById('time-slider').value")?;
    let step: usize = value.as_str().unwrap_or("0").parse().unwrap_or(0);
    if step == 0 {
        return Err("playing did not advance the slider".into());
    }
    // A screenshot of the page is not blank: many distinct colours, not all white.
    let png = browser.screenshot()?;
    check_not_blank(&png)?;
    browser.no_errors("while animating")
}

/// A sweep of 4 paper runs from other starts, beside the report; returns its `sweep.html`.
fn small_sweep(report: &Path) -> PathBuf {
    let dir = report.with_file_name("sweep");
    let file = report.with_file_name("sweep.toml");
    std::fs::write(
        &file,
        format!(
            "scenario = \"{}/../../scenarios/paper.toml\"\nruns = 4\nseed = 2\n[vary]\n\"initial.state\" = {{ uniform = [[-0.3, -0.3, 0, 0], [0.3, 0.3, 0.5, 0.5]] }}\n",
            env!("CARGO_MANIFEST_DIR")
        ),
    )
    .expect("the sweep file is written");
    let o = Command::new(env!("CARGO_BIN_EXE_bcbf"))
        .args(["sweep", "--quiet", "--out"])
        .arg(&dir)
        .arg(&file)
        .output()
        .expect("the binary runs");
    assert!(
        matches!(o.status.code(), Some(0 | 1)),
        "stderr: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    dir.join("sweep.html")
}

/// The sweep page loads without console errors, its summary table says what summary.json says,
/// and every figure is drawn (a non-empty box) and the page is not blank.
fn sweep_page(browser: &mut Browser, page: &Path) -> Checked {
    browser.open(page, "bcbf sweep")?;
    let summary: Value = serde_json::from_str(
        &std::fs::read_to_string(page.with_file_name("summary.json")).map_err(|e| e.to_string())?,
    )
    .map_err(|e| e.to_string())?;
    let runs = browser.evaluate("document.querySelector('td[data-key=\"runs\"]').textContent")?;
    if runs.as_str() != Some(summary["runs"].to_string().as_str()) {
        return Err(format!(
            "the page says {runs} runs, summary.json {}",
            summary["runs"]
        ));
    }
    let boxes = browser.evaluate(
        "[...document.querySelectorAll('figure svg')].map(s => { const r = s.getBoundingClientRect(); return [r.width, r.height]; })",
    )?;
    let boxes = boxes.as_array().cloned().unwrap_or_default();
    // Outcomes, robustness and one figure per drawn value (4 state components).
    if boxes.len() != 6 || boxes.iter().any(|b| b[0].as_f64().unwrap_or(0.0) < 100.0) {
        return Err(format!("sweep figures: {boxes:?}"));
    }
    let shot = browser.screenshot()?;
    check_not_blank(&shot)?;
    browser.no_errors("on the sweep page")
}

fn distance(a: &Value, b: &Value) -> f64 {
    let at = |v: &Value, i: usize| v[i].as_f64().unwrap_or(f64::NAN);
    ((at(a, 0) - at(b, 0)).powi(2) + (at(a, 1) - at(b, 1)).powi(2)).sqrt()
}

fn check_not_blank(png_bytes: &[u8]) -> Checked {
    let decoder = png::Decoder::new(png_bytes);
    let mut reader = decoder
        .read_info()
        .map_err(|e| format!("screenshot PNG: {e}"))?;
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| format!("screenshot PNG: {e}"))?;
    let channels = info.color_type.samples();
    let pixels = &buf[..info.buffer_size()];
    let mut colours = std::collections::HashSet::new();
    let mut non_white = 0usize;
    for px in pixels.chunks(channels) {
        let rgb = (
            px[0],
            px.get(1).copied().unwrap_or(px[0]),
            px.get(2).copied().unwrap_or(px[0]),
        );
        if rgb != (255, 255, 255) {
            non_white += 1;
        }
        colours.insert(rgb);
    }
    let total = pixels.len() / channels;
    if info.width < 200 || info.height < 200 {
        return Err(format!("screenshot is {}×{}", info.width, info.height));
    }
    if colours.len() < 50 || non_white * 50 < total {
        return Err(format!(
            "screenshot looks blank: {} colours, {non_white} of {total} pixels not white",
            colours.len()
        ));
    }
    Ok(())
}
