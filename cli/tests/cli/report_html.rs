//! `ppt experiment`'s `report.html` in headless Chromium (#15): a suite of two tiny simulated
//! studies (end-to-end and quality) is written, then the suite page and each study's page are
//! opened from disk. Every page must show its tables (the headers and numbers of
//! `results.json`, as `report.md` has them) and decode every image (the plots and example
//! scenes), a screenshot must show a painted page (a table header, a bar chart, scene colours),
//! and no page may request anything over the network.
//!
//! The network check: Chromium runs with `--proxy-server` pointing at a listener of this test,
//! so any http, https or ws request of a page arrives there (and gets a 403). A control page
//! with an external image first shows that the listener sees page requests; the report pages
//! must then cause none (Chromium's own update and clock checks, made at start-up whatever the
//! page, are named and printed, not counted). Chromium and the listener run inside
//! `scripts/netns` (loopback only): this test re-runs its own binary there for the browser part.
//! Without Chromium the test is skipped, and fails under `CI` (`.ci/run` installs it).

use std::io::{Read, Write};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::common;

/// The browser part, run by the outer test inside the namespace.
const INNER: &str = "report_html::report_pages_in_chromium";
/// Where the inner part finds the written suite.
const DIR_VAR: &str = "PPT_REPORT_HTML_DIR";
/// The control page's external host (`.invalid` never resolves).
const PROBE_HOST: &str = "ppt-report-probe.invalid";
/// Screenshot size.
const WINDOW: (u32, u32) = (1280, 2400);

const TINY: &str = r#"
name = "tiny KIND"
kind = "KIND"
seeds = [1, 2, 3]
e2e_source = "lidar_good+ab3dmot"

[sim]
scenarios = ["urban"]
train_worlds = 1
val_worlds = 1
seconds = 20.0
agents = 40
detectors = ["lidar_good", "radar_noisy"]
trackers = ["ab3dmot"]
label_range_m = 50.0

[forecast]
hz = 2.0
past_steps = 4
future_steps = 6
d_model = 16
modes = 6
epochs = 1
finetune_epochs = 1
lr = 1e-3
finetune_lr_scale = 0.1
batch_scenes = 16
patience = 2
stride = 1
"#;

/// The study folders of the suite, in the order they are run.
const STUDIES: [&str; 2] = ["e2e", "quality"];

/// `chromium` on the PATH, or `None` (SKIP) where absent; a failure under CI.
fn chromium() -> Option<PathBuf> {
    let found = std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths)
            .map(|d| d.join("chromium"))
            .find(|p| p.is_file())
    });
    if found.is_none() {
        assert!(
            !ppt_testkit::required(),
            "chromium is not on the PATH (CI is set, so this is a failure; .ci/run installs \
             Debian's chromium package)"
        );
        eprintln!("SKIP: chromium is not on the PATH (apt-get install chromium)");
    }
    found
}

fn netns_works() -> bool {
    Command::new(common::workspace_root().join("scripts/netns"))
        .arg("true")
        .output()
        .is_ok_and(|o| o.status.success())
}

#[test]
fn report_html_opens_offline_in_headless_chromium() {
    let Some(chromium) = chromium() else {
        return;
    };
    let dir = tempfile::tempdir().expect("tempdir");
    let mut configs = Vec::new();
    for kind in STUDIES {
        let path = dir.path().join(format!("{kind}.toml"));
        std::fs::write(&path, TINY.replace("KIND", kind)).expect("write config");
        configs.push(path.to_str().expect("utf-8 path").to_string());
    }
    let out = dir.path().join("suite");
    let mut args: Vec<&str> = vec!["experiment"];
    args.extend(configs.iter().map(String::as_str));
    args.extend(["--out", out.to_str().expect("utf-8 path")]);
    common::ppt(&args);

    for page in pages(&out) {
        static_checks(&page);
    }
    for study in STUDIES {
        let md = std::fs::read_to_string(out.join(study).join("report.md")).expect("report.md");
        for text in cell_texts(&results(&out.join(study))) {
            assert!(md.contains(&text), "{study}/report.md lacks {text}");
        }
        assert!(md.contains("## Example scenes"), "{md}");
    }

    if netns_works() {
        let run = Command::new(common::workspace_root().join("scripts/netns"))
            .arg(std::env::current_exe().expect("test binary"))
            .args([INNER, "--exact", "--include-ignored", "--nocapture"])
            .env(DIR_VAR, dir.path())
            .output()
            .expect("running the browser checks under scripts/netns");
        let stdout = String::from_utf8_lossy(&run.stdout);
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(
            run.status.success() && stdout.contains("1 passed"),
            "browser checks inside scripts/netns failed:\n{stdout}\n{stderr}"
        );
        eprint!("{stderr}");
    } else {
        assert!(
            !ppt_testkit::required(),
            "cannot create a network namespace (scripts/netns) under CI"
        );
        eprintln!("note: no network namespace here; Chromium runs with the proxy only");
        browser_checks(&chromium, dir.path());
    }
}

/// The browser part of [`report_html_opens_offline_in_headless_chromium`], which runs it inside
/// `scripts/netns` with the written suite in `PPT_REPORT_HTML_DIR`.
#[test]
#[ignore = "part of report_html_opens_offline_in_headless_chromium, which runs it in scripts/netns"]
fn report_pages_in_chromium() {
    let Some(dir) = std::env::var_os(DIR_VAR) else {
        eprintln!(
            "SKIP: {DIR_VAR} is not set (report_html_opens_offline_in_headless_chromium sets it)"
        );
        return;
    };
    let chromium = chromium().expect("chromium on the PATH inside the namespace");
    browser_checks(&chromium, Path::new(&dir));
}

/// The suite page and each study's page.
fn pages(out: &Path) -> Vec<PathBuf> {
    let mut pages = vec![out.join("report.html")];
    pages.extend(STUDIES.iter().map(|s| out.join(s).join("report.html")));
    pages
}

fn results(study: &Path) -> Value {
    let text = std::fs::read_to_string(study.join("results.json")).expect("results.json");
    serde_json::from_str(&text).expect("results.json parses")
}

/// Every table's column headers, as the page writes them.
fn headers(json: &Value) -> Vec<String> {
    let mut out = Vec::new();
    for t in json["tables"].as_array().expect("tables") {
        for c in t["columns"].as_array().expect("columns") {
            out.push(format!(
                "<th scope=\"col\">{}</th>",
                c.as_str().expect("column name")
            ));
        }
    }
    out
}

/// Mean ± std of each table's first cell, computed here from the per-seed values (NaN where
/// a value is not a number, as the report writes it).
fn cell_texts(json: &Value) -> Vec<String> {
    let mut out = Vec::new();
    for t in json["tables"].as_array().expect("tables") {
        let values: Vec<f64> = t["cells"][0][0]["values"]
            .as_array()
            .expect("values")
            .iter()
            .map(|v| v.as_f64().unwrap_or(f64::NAN))
            .collect();
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let std = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        out.push(format!("{mean:.3} ± {std:.3}"));
    }
    out
}

fn tables_of(json: &Value) -> usize {
    json["tables"].as_array().map_or(0, Vec::len)
}

/// The values of every `NAME="..."` attribute of `html`.
fn attributes<'a>(html: &'a str, name: &str) -> Vec<&'a str> {
    let key = format!(" {name}=\"");
    html.match_indices(&key)
        .filter_map(|(i, _)| {
            let rest = html.get(i + key.len()..)?;
            rest.find('"').and_then(|end| rest.get(..end))
        })
        .collect()
}

/// What the file itself must be: no URL of any scheme, images only as `data:` PNGs, links only
/// relative, no CSS `url(...)` or `@import`, and the policy that forbids loading anything.
fn static_checks(page: &Path) {
    let html = std::fs::read_to_string(page).expect("report.html");
    let name = page.display();
    for scheme in ["http:", "https:", "ws:", "wss:", "ftp:", "file:"] {
        assert!(!html.contains(scheme), "{name} contains {scheme}");
    }
    for css in ["url(", "@import"] {
        assert!(!html.contains(css), "{name} contains {css}");
    }
    let srcs = attributes(&html, "src");
    assert!(!srcs.is_empty(), "{name} has no image");
    for src in srcs {
        assert!(
            src.starts_with("data:image/png;base64,"),
            "{name}: src {}",
            &src[..src.len().min(60)]
        );
    }
    for href in attributes(&html, "href") {
        assert!(
            !href.contains(':') && !href.starts_with('/') && href.ends_with(".html"),
            "{name}: href {href}"
        );
    }
    assert!(
        html.contains("http-equiv=\"Content-Security-Policy\" content=\"default-src 'none';"),
        "{name} has no Content-Security-Policy"
    );
}

/// A listener standing in for an HTTP proxy: it records the first line of every request (a
/// `CONNECT host:443` for https, `GET http://host/...` for http) and answers 403.
struct Proxy {
    port: u16,
    requests: Arc<Mutex<Vec<String>>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Proxy {
    fn start() -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").expect("bind the proxy listener");
        listener.set_nonblocking(true).expect("non-blocking");
        let port = listener.local_addr().expect("local address").port();
        let requests = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (seen, halt) = (Arc::clone(&requests), Arc::clone(&stop));
        let thread = std::thread::spawn(move || {
            while !halt.load(Ordering::Relaxed) {
                match listener.accept() {
                    Ok((mut stream, _)) => {
                        let _ = stream.set_nonblocking(false);
                        let _ = stream.set_read_timeout(Some(Duration::from_secs(2)));
                        let mut head = Vec::new();
                        let mut buf = [0u8; 1024];
                        while !head.windows(4).any(|w| w == b"\r\n\r\n") && head.len() < 16384 {
                            match stream.read(&mut buf) {
                                Ok(0) | Err(_) => break,
                                Ok(n) => head.extend_from_slice(&buf[..n]),
                            }
                        }
                        let text = String::from_utf8_lossy(&head);
                        let first = text.lines().next().unwrap_or("<no request line>");
                        if let Ok(mut r) = seen.lock() {
                            r.push(first.to_string());
                        }
                        let _ = stream.write_all(
                            b"HTTP/1.1 403 Forbidden\r\nContent-Length: 0\r\nConnection: close\r\n\r\n",
                        );
                    }
                    Err(_) => std::thread::sleep(Duration::from_millis(10)),
                }
            }
        });
        Self {
            port,
            requests,
            stop,
            thread: Some(thread),
        }
    }

    /// The requests recorded so far, which are then forgotten.
    fn take(&self) -> Vec<String> {
        std::mem::take(&mut *self.requests.lock().expect("requests"))
    }
}

impl Drop for Proxy {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The host a recorded request line is for.
fn host_of(request: &str) -> &str {
    let target = request.split_whitespace().nth(1).unwrap_or("");
    let target = target
        .strip_prefix("http://")
        .or_else(|| target.strip_prefix("ws://"))
        .unwrap_or(target);
    let host = target.split(['/', '?']).next().unwrap_or("");
    host.rsplit_once(':').map_or(host, |(h, _)| h)
}

struct Browser<'a> {
    chromium: &'a Path,
    profile: PathBuf,
    port: u16,
}

impl Browser<'_> {
    /// Runs headless Chromium on `page` with `mode` (`--dump-dom` or `--screenshot=...`) and
    /// returns its stdout; fails after 90 s.
    fn run(&self, mode: &[String], page: &Path) -> String {
        let url = format!("file://{}", page.display());
        let mut child = Command::new(self.chromium)
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--no-first-run",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--disable-default-apps",
                "--disable-extensions",
                "--disable-features=NetworkTimeServiceQuerying",
                "--disable-dev-shm-usage",
                "--hide-scrollbars",
                "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
            ])
            .arg(format!("--user-data-dir={}", self.profile.display()))
            .arg(format!("--proxy-server=http://127.0.0.1:{}", self.port))
            .args(mode)
            .arg(&url)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start chromium");
        let mut stdout = child.stdout.take().expect("stdout");
        let reader = std::thread::spawn(move || {
            let mut s = String::new();
            let _ = stdout.read_to_string(&mut s);
            s
        });
        let mut stderr = child.stderr.take().expect("stderr");
        let err_reader = std::thread::spawn(move || {
            let mut s = String::new();
            let _ = stderr.read_to_string(&mut s);
            s
        });
        let start = Instant::now();
        let status = loop {
            if let Some(status) = child.try_wait().expect("wait for chromium") {
                break status;
            }
            if start.elapsed() > Duration::from_secs(90) {
                let _ = child.kill();
                let _ = child.wait();
                panic!("chromium {mode:?} {url} took over 90 s");
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        let out = reader.join().unwrap_or_default();
        let err = err_reader.join().unwrap_or_default();
        assert!(status.success(), "chromium {mode:?} {url}: {status}\n{err}");
        out
    }
}

/// The number in `name="N"` on the DOM's `<body>`.
fn body_count(dom: &str, name: &str) -> Option<usize> {
    let body = dom.get(dom.find("<body")?..)?;
    let body = body.get(..body.find('>')?)?;
    attributes(body, name).first()?.parse().ok()
}

/// Pixels of `shot` within 3 of `colour` in every channel.
fn count_near(shot: &ppt_testkit::Rgba, colour: [u8; 3]) -> usize {
    shot.iter()
        .filter(|p| (0..3).all(|c| p[c].abs_diff(colour[c]) <= 3))
        .count()
}

fn browser_checks(chromium: &Path, dir: &Path) {
    let out = dir.join("suite");
    let proxy = Proxy::start();
    let browser = Browser {
        chromium,
        profile: dir.join("chromium-profile"),
        port: proxy.port,
    };
    let started = Instant::now();

    // Control: a page with an external image and style must be seen by the listener.
    let control = dir.join("control.html");
    std::fs::write(
        &control,
        format!(
            "<!DOCTYPE html><html><head><link rel=\"stylesheet\" href=\"https://{PROBE_HOST}/a.css\">\
             </head><body><img src=\"http://{PROBE_HOST}/x.png\"></body></html>"
        ),
    )
    .expect("write control page");
    browser.run(&["--dump-dom".to_string()], &control);
    let seen = proxy.take();
    assert!(
        seen.iter().any(|r| host_of(r) == PROBE_HOST),
        "the listener saw no request of the control page: {seen:?}"
    );

    // Baseline: the hosts Chromium contacts on its own (component updater, network clock,
    // whatever a version adds: 148 asks for www.google.com at start-up whatever switches are
    // given) are those it contacts on an empty page, in both modes the report pages run in.
    // Requests to them are not a page's; the pages' own references are held to none by
    // `static_checks` and their Content-Security-Policy.
    let blank = dir.join("blank.html");
    std::fs::write(&blank, "<!DOCTYPE html><html><body></body></html>").expect("write blank page");
    browser.run(&["--dump-dom".to_string()], &blank);
    browser.run(
        &[
            format!("--screenshot={}", dir.join("shot-blank.png").display()),
            format!("--window-size={},{}", WINDOW.0, WINDOW.1),
        ],
        &blank,
    );
    let mut browser_hosts: Vec<String> = seen
        .iter()
        .chain(proxy.take().iter())
        .map(|r| host_of(r).to_string())
        .filter(|h| h != PROBE_HOST)
        .collect();
    browser_hosts.sort();
    browser_hosts.dedup();

    let mut own = Vec::new();
    for page in pages(&out) {
        let html = std::fs::read_to_string(&page).expect("report.html");
        let study = page.parent().expect("folder");
        let jsons: Vec<Value> = if study == out {
            STUDIES.iter().map(|s| results(&out.join(s))).collect()
        } else {
            vec![results(study)]
        };
        let dom = browser.run(&["--dump-dom".to_string()], &page);
        let name = page.display();
        let images = html.matches("<img ").count();
        assert!(images > 0, "{name}");
        assert_eq!(
            body_count(&dom, "data-images-total"),
            Some(images),
            "{name}: images counted by the page's script"
        );
        assert_eq!(
            body_count(&dom, "data-images-decoded"),
            Some(images),
            "{name}: every image decodes (naturalWidth > 0)"
        );
        let tables: usize = jsons.iter().map(tables_of).sum();
        assert!(tables > 0);
        assert_eq!(dom.matches("<table>").count(), tables, "{name}: tables");
        for json in &jsons {
            for h in headers(json) {
                assert!(dom.contains(&h), "{name}: header {h} missing");
            }
            for text in cell_texts(json) {
                assert!(dom.contains(&text), "{name}: cell {text} missing");
            }
        }

        let shot_path = dir.join(format!(
            "shot-{}.png",
            study.file_name().and_then(|s| s.to_str()).unwrap_or("page")
        ));
        browser.run(
            &[
                format!("--screenshot={}", shot_path.display()),
                format!("--window-size={},{}", WINDOW.0, WINDOW.1),
            ],
            &page,
        );
        let shot = ppt_testkit::read_png(&shot_path).expect("the screenshot decodes");
        assert_eq!((shot.width, shot.height), WINDOW, "{name}");
        let total = shot.pixels.len() / 4;
        let ink = shot
            .iter()
            .filter(|p| p[0] < 200 || p[1] < 200 || p[2] < 200)
            .count();
        let mut colours: Vec<[u8; 4]> = shot.iter().collect();
        colours.sort_unstable();
        colours.dedup();
        eprintln!(
            "{name}: {images} images decoded, {tables} tables; screenshot {:.1}% ink, {} colours",
            100.0 * ink as f64 / total as f64,
            colours.len()
        );
        assert!(ink * 100 > total, "{name}: screenshot nearly blank");
        assert!(colours.len() > 200, "{name}: {} colours", colours.len());
        // The table header's background, painted.
        assert!(
            count_near(&shot, [0xec, 0xef, 0xe9]) > 2000,
            "{name}: no table header in the screenshot"
        );
        if study.file_name().and_then(|s| s.to_str()) == Some("e2e") {
            // The bar chart's first bar (plotters' blue at 60% on white) and the scenes'
            // pedestrian and car colours.
            assert!(count_near(&shot, [102, 102, 255]) > 2000, "{name}: no bars");
            let classes = [
                ppt_geometry::ObjectClass::Car.colour(),
                ppt_geometry::ObjectClass::Pedestrian.colour(),
            ];
            let painted: usize = classes.iter().map(|&c| count_near(&shot, c)).sum();
            assert!(painted > 200, "{name}: no scene objects ({painted} pixels)");
        }
        own.extend(proxy.take());
    }
    std::thread::sleep(Duration::from_millis(200));
    own.extend(proxy.take());
    let (browser_own, page_made): (Vec<String>, Vec<String>) = own
        .into_iter()
        .partition(|r| browser_hosts.iter().any(|h| h == host_of(r)));
    assert!(
        page_made.is_empty(),
        "the report pages made network requests: {page_made:?}"
    );
    eprintln!(
        "no request from the report pages ({} of Chromium's own to {:?} ignored); browser \
         checks {:.1} s",
        browser_own.len(),
        browser_hosts,
        started.elapsed().as_secs_f64()
    );
}
