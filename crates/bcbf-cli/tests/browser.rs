//! The HTML report in a real browser: Debian's Chromium, headless, driven through chromedriver
//! (WebDriver, with the fantoccini client). The test runs `bcbf run` on the paper scenario, opens
//! its `report.html` from disk and checks that the page loads with no console errors, that moving
//! the time slider moves the robot, that the play button advances time, and that a screenshot of
//! the page is not blank.
//!
//! When chromium or chromedriver is not installed the test fails if the environment variable `CI`
//! is set (CI installs both, see `.ci/run`); otherwise it is skipped, visibly: it writes
//! `skipped: the browser test (...)` to the test run's stderr, which `cargo test` shows even for a
//! passing test, and appends the line to `skipped-tests.txt` in Cargo's temporary directory for
//! integration tests (`target/tmp/`), from which `.ci/run` prints a summary.
//! All traffic is to chromedriver on a free localhost port; chromedriver is killed at the end.

use fantoccini::wd::WebDriverCompatibleCommand;
use fantoccini::{Client, ClientBuilder, Locator};
use serde_json::{json, Value};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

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

/// Kills chromedriver when the test ends, however it ends.
struct Driver(Child);

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free localhost port")
}

fn wait_for_port(port: u16, limit: Duration) -> bool {
    let start = Instant::now();
    while start.elapsed() < limit {
        if TcpStream::connect(("127.0.0.1", port)).is_ok() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    false
}

/// chromedriver's log endpoint (not in the W3C standard): the browser console's entries.
#[derive(Debug)]
struct BrowserLog;

impl WebDriverCompatibleCommand for BrowserLog {
    fn endpoint(
        &self,
        base_url: &url::Url,
        session_id: Option<&str>,
    ) -> Result<url::Url, url::ParseError> {
        base_url.join(&format!(
            "session/{}/se/log",
            session_id.unwrap_or_default()
        ))
    }

    fn method_and_body(&self, _: &url::Url) -> (http::Method, Option<String>) {
        (
            http::Method::POST,
            Some(json!({"type": "browser"}).to_string()),
        )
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
    let (Some(chromium), Some(chromedriver)) = (
        find(&["chromium", "chromium-browser"]),
        find(&["chromedriver"]),
    ) else {
        if std::env::var_os("CI").is_some() {
            panic!(
                "chromium or chromedriver is not installed, and CI is set: the browser test must \
                 run in CI (.ci/run installs the Debian packages chromium and chromium-driver)"
            );
        }
        skip("chromium or chromedriver is not installed; install Debian's chromium and chromium-driver to run it");
        return;
    };
    let report = paper_report();
    let sweep = small_sweep(&report);
    let profile = report.with_file_name("chromium-profile");
    let port = free_port();
    let driver = Driver(
        Command::new(&chromedriver)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("chromedriver starts"),
    );
    assert!(
        wait_for_port(port, Duration::from_secs(20)),
        "chromedriver did not listen on port {port}"
    );
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("a tokio runtime");
    runtime.block_on(check_report(port, &chromium, &profile, &report, &sweep));
    drop(driver);
}

async fn check_report(port: u16, chromium: &Path, profile: &Path, report: &Path, sweep: &Path) {
    let caps = json!({
        "goog:chromeOptions": {
            "binary": chromium.to_string_lossy(),
            "args": [
                "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                "--disable-dev-shm-usage", "--window-size=1280,1400",
                format!("--user-data-dir={}", profile.display()),
            ],
        },
        "goog:loggingPrefs": { "browser": "ALL" },
    });
    let Value::Object(caps) = caps else {
        unreachable!("a JSON object")
    };
    let client = ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
        .capabilities(caps)
        .connect(&format!("http://127.0.0.1:{port}"))
        .await
        .expect("a WebDriver session in headless chromium");
    let mut result = scenario(&client, report).await;
    if result.is_ok() {
        result = sweep_page(&client, sweep).await;
    }
    let _ = client.close().await;
    if let Err(e) = result {
        panic!("{e}");
    }
}

type Checked = Result<(), String>;

async fn scenario(client: &Client, report: &Path) -> Checked {
    let url = format!("file://{}", report.display());
    client
        .goto(&url)
        .await
        .map_err(|e| format!("goto {url}: {e}"))?;
    let title = client.title().await.map_err(|e| e.to_string())?;
    if !title.contains("bcbf report") {
        return Err(format!("unexpected page title {title:?}"));
    }
    // The page loaded without errors in the console.
    let log = client
        .issue_cmd(BrowserLog)
        .await
        .map_err(|e| e.to_string())?;
    let errors: Vec<&Value> = log
        .as_array()
        .into_iter()
        .flatten()
        .filter(|e| e["level"] == "SEVERE")
        .collect();
    if !errors.is_empty() {
        return Err(format!("console errors on load: {errors:?}"));
    }
    let robot = || async {
        client
            .execute(
                "const r = document.getElementById('robot').getBoundingClientRect();\
                 return [r.x + r.width / 2, r.y + r.height / 2];",
                vec![],
            )
            .await
            .map_err(|e| e.to_string())
    };
    let before = robot().await?;
    let label_before = text_of(client, "time-label").await?;
    // Move the slider with the keyboard, as a person would: End jumps to the last step.
    let slider = client
        .find(Locator::Id("time-slider"))
        .await
        .map_err(|e| format!("no #time-slider: {e}"))?;
    slider
        .send_keys("\u{E010}")
        .await
        .map_err(|e| format!("keys to the slider: {e}"))?;
    let after = robot().await?;
    let moved = distance(&before, &after);
    if moved.is_nan() || moved <= 50.0 {
        return Err(format!(
            "the robot did not move with the slider: {before} → {after}"
        ));
    }
    let label_after = text_of(client, "time-label").await?;
    if label_after == label_before || !label_after.contains("6.000") {
        return Err(format!("time label {label_before:?} → {label_after:?}"));
    }
    // Back to the start with Home, then play for a moment: time advances by itself.
    slider
        .send_keys("\u{E011}")
        .await
        .map_err(|e| e.to_string())?;
    let home = robot().await?;
    if distance(&home, &before) > 1.0 {
        return Err(format!(
            "Home did not return the robot to the start: {home} vs {before}"
        ));
    }
    client
        .find(Locator::Id("play"))
        .await
        .map_err(|e| format!("no #play: {e}"))?
        .click()
        .await
        .map_err(|e| e.to_string())?;
    tokio::time::sleep(Duration::from_millis(700)).await;
    let value = slider.prop("value").await.map_err(|e| e.to_string())?;
    let step: usize = value.as_deref().unwrap_or("0").parse().unwrap_or(0);
    if step == 0 {
        return Err("playing did not advance the slider".into());
    }
    // A screenshot of the page is not blank: many distinct colours, not all white.
    let png = client.screenshot().await.map_err(|e| e.to_string())?;
    check_not_blank(&png)?;
    let log = client
        .issue_cmd(BrowserLog)
        .await
        .map_err(|e| e.to_string())?;
    let severe = log
        .as_array()
        .into_iter()
        .flatten()
        .any(|e| e["level"] == "SEVERE");
    if severe {
        return Err(format!("console errors while animating: {log}"));
    }
    Ok(())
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
async fn sweep_page(client: &Client, page: &Path) -> Checked {
    let url = format!("file://{}", page.display());
    client
        .goto(&url)
        .await
        .map_err(|e| format!("goto {url}: {e}"))?;
    let title = client.title().await.map_err(|e| e.to_string())?;
    if !title.contains("bcbf sweep") {
        return Err(format!("unexpected sweep page title {title:?}"));
    }
    let log = client
        .issue_cmd(BrowserLog)
        .await
        .map_err(|e| e.to_string())?;
    if log
        .as_array()
        .into_iter()
        .flatten()
        .any(|e| e["level"] == "SEVERE")
    {
        return Err(format!("console errors on the sweep page: {log}"));
    }
    let summary: Value = serde_json::from_str(
        &std::fs::read_to_string(page.with_file_name("summary.json")).map_err(|e| e.to_string())?,
    )
    .map_err(|e| e.to_string())?;
    let runs = client
        .execute(
            "return document.querySelector('td[data-key=\"runs\"]').textContent;",
            vec![],
        )
        .await
        .map_err(|e| e.to_string())?;
    if runs.as_str() != Some(summary["runs"].to_string().as_str()) {
        return Err(format!(
            "the page says {runs} runs, summary.json {}",
            summary["runs"]
        ));
    }
    let boxes = client
        .execute(
            "return [...document.querySelectorAll('figure svg')].map(s => { const r = s.getBoundingClientRect(); return [r.width, r.height]; });",
            vec![],
        )
        .await
        .map_err(|e| e.to_string())?;
    let boxes = boxes.as_array().cloned().unwrap_or_default();
    // Outcomes, robustness and one figure per drawn value (4 state components).
    if boxes.len() != 6 || boxes.iter().any(|b| b[0].as_f64().unwrap_or(0.0) < 100.0) {
        return Err(format!("sweep figures: {boxes:?}"));
    }
    let shot = client.screenshot().await.map_err(|e| e.to_string())?;
    check_not_blank(&shot)
}

async fn text_of(client: &Client, id: &str) -> Result<String, String> {
    client
        .find(Locator::Id(id))
        .await
        .map_err(|e| format!("no #{id}: {e}"))?
        .text()
        .await
        .map_err(|e| e.to_string())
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
