//! The dashboard in a real browser: headless Chromium loads the page while a thread
//! streams synthetic measurements into it, and the test reads the page's DOM.
//!
//! The feeder stands in for the service: events of `simulate(Scene::Mixed, 600, 1)`
//! (and a DOPC scene for a second instrument) go through the real feature, pixelation
//! and direct-law code; the class is the simulation's ground-truth class (the test is
//! about the dashboard, not the mixture), running per-class statistics and the
//! collective fit are computed from the events so far, and the decision latency is the
//! measured time of that per-event computation. The mixed instrument says its model
//! is deconvolved and announces one model change (in its fourth report); the DOPC one
//! says neither.
#![cfg(feature = "dashboard")]

use guvsort::dashboard::{
    dashboard_channel, ClassFit, DashboardConfig, DashboardEvent, DashboardReport, DashboardSender,
    DashboardServer, DashboardUpdate,
};
use guvsort::features::FeatureExtractor;
use guvsort::mixture::MixtureKind;
use guvsort::physics::laws::ln_scale;
use guvsort::physics::{pixelation_offset, CollectiveLaw, DirectLaw};
use guvsort::simulate::{simulate, Scene};
use guvsort_proto::{class_flags, ClassStats, ModelChange, PopulationReport, ReasonCode, Verdict};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const CHROMIUM: &str = "/usr/bin/chromium";

/// Running statistics of one class, as the service would keep them.
#[derive(Default, Clone)]
struct Running {
    lnk: Vec<f64>,
    // Least squares D = s·A + c over all members (censored ones too, SCIENCE §6).
    n: f64,
    sa: f64,
    sd: f64,
    saa: f64,
    sad: f64,
    sdd: f64,
}

impl Running {
    fn add(&mut self, a: f64, d: f64, lnk: Option<f64>) {
        self.n += 1.0;
        self.sa += a;
        self.sd += d;
        self.saa += a * a;
        self.sad += a * d;
        self.sdd += d * d;
        if let Some(l) = lnk {
            self.lnk.push(l);
        }
    }
    /// (slope, intercept, standard error of the slope).
    fn fit(&self) -> Option<(f64, f64, f64)> {
        if self.n < 5.0 {
            return None;
        }
        let sxx = self.saa - self.sa * self.sa / self.n;
        let sxy = self.sad - self.sa * self.sd / self.n;
        let syy = self.sdd - self.sd * self.sd / self.n;
        if sxx <= 0.0 {
            return None;
        }
        let s = sxy / sxx;
        let c = (self.sd - s * self.sa) / self.n;
        let resid = (syy - s * sxy).max(0.0) / (self.n - 2.0);
        Some((s, c, (resid / sxx).sqrt()))
    }
}

/// The model change the mixed instrument announces from its report `CHANGE_REPORT` on:
/// ln K means and weights of its three classes, old and new.
const CHANGE_REPORT: u64 = 3;
const CHANGE_OLD: ([f64; 3], [f64; 3]) = ([-2.5, -1.7, 0.9], [0.1, 0.45, 0.45]);
const CHANGE_NEW: ([f64; 3], [f64; 3]) = ([-2.4, -1.6, 1.0], [0.08, 0.47, 0.45]);

/// (instrument, class, weight, ln K mean, ln K sd) of one class in one report.
type SentComponent = (String, u8, f64, f64, f64);

/// What the feeders sent, for the checks of the page against it.
#[derive(Default)]
struct Sent {
    /// Every class of every report.
    components: Mutex<Vec<SentComponent>>,
    /// The change's `at_event` and the `time_ns` of the report that announced it.
    change_at_event: AtomicU64,
    change_time_ns: AtomicU64,
}

/// One instrument's feeder state.
struct Feeder {
    id: String,
    tx: DashboardSender,
    sim: guvsort::simulate::SimMeasurement,
    ln_scale: f64,
    classes: Vec<Running>,
    fx: FeatureExtractor,
    decisions: [u64; guvsort_proto::MAX_REASONS],
    events_in: u64,
    lat: hdrhistogram::Histogram<u64>,
    batch: Vec<DashboardEvent>,
    report_index: u64,
    t_offset: f64,
    /// Announces a model change and says its model is deconvolved (the mixed one).
    announces: bool,
    sent: Arc<Sent>,
}

impl Feeder {
    fn new(id: &str, scene: Scene, tx: DashboardSender, sent: Arc<Sent>) -> Feeder {
        let sim = simulate(scene, 600, 1);
        let p = &sim.params;
        let ls = ln_scale(sim.viscosity_mpa_s, p.flow_rate_ul_s, p.channel_width_um);
        let n_classes = if sim.events.iter().any(|e| e.true_class == 2) {
            3
        } else {
            2
        };
        Feeder {
            id: id.into(),
            tx,
            sim,
            ln_scale: ls,
            classes: vec![Running::default(); n_classes],
            fx: FeatureExtractor::new(),
            decisions: [0; guvsort_proto::MAX_REASONS],
            events_in: 0,
            lat: hdrhistogram::Histogram::new(3).unwrap(),
            batch: Vec::new(),
            report_index: 0,
            t_offset: 0.0,
            announces: scene == Scene::Mixed,
            sent,
        }
    }

    /// One pass over the scene's events (indices continue across passes).
    fn pass(&mut self, stop: &AtomicBool) {
        let l = self.sim.params.channel_width_um;
        let law = DirectLaw::default();
        let n = self.sim.events.len();
        for i in 0..n {
            if stop.load(Ordering::Relaxed) {
                return;
            }
            let t0 = Instant::now();
            let e = &self.sim.events[i];
            let idx = self.events_in;
            self.events_in += 1;
            let Ok(f) = self.fx.compute(&e.contour, 0.34) else {
                self.decisions[ReasonCode::REJECT_CONTOUR.code() as usize] += 1;
                continue;
            };
            let d = f.deform - pixelation_offset(f.area_um, 0.34);
            let k = law.ln_k(d, f.area_um, l, self.ln_scale);
            let class = (e.true_class as usize).min(self.classes.len() - 1);
            let (verdict, reason) = if f.area_ratio > 1.03 {
                (Verdict::Reject, ReasonCode::REJECT_POROSITY)
            } else if k.censored() {
                (Verdict::NoSort, ReasonCode::STIFF_CENSORED)
            } else if class == self.classes.len() - 1 && class > 0 {
                (Verdict::Sort, ReasonCode::SORT)
            } else {
                (Verdict::NoSort, ReasonCode::NOT_TARGET)
            };
            self.decisions[reason.code() as usize] += 1;
            self.classes[class].add(f.area_um, d, (!k.censored()).then_some(k.ln_k));
            self.lat
                .record(t0.elapsed().as_nanos().max(1) as u64)
                .unwrap();
            self.batch.push(DashboardEvent {
                event_index: idx,
                area_um: f.area_um as f32,
                deform_corrected: d as f32,
                ln_k: (!k.censored()).then_some(k.ln_k as f32),
                class: class as i8,
                verdict: verdict.code(),
                reason: reason.code(),
            });
            if self.batch.len() == 10 {
                self.tx.try_send(DashboardUpdate::Events {
                    instrument: self.id.clone(),
                    events: std::mem::take(&mut self.batch),
                });
            }
            if self.events_in.is_multiple_of(30) {
                self.report(self.t_offset + e.time_s);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        self.t_offset += self.sim.events.last().map_or(1.0, |e| e.time_s);
    }

    fn report(&mut self, time_s: f64) {
        let mut r = PopulationReport::new(1, self.report_index, (time_s * 1e9) as u64);
        if self.announces && self.report_index >= CHANGE_REPORT {
            if self.report_index == CHANGE_REPORT {
                self.sent
                    .change_at_event
                    .store(self.events_in - 5, Ordering::Relaxed);
                self.sent.change_time_ns.store(r.time_ns, Ordering::Relaxed);
            }
            r.model_changes = 1;
            r.last_change = ModelChange {
                at_event: self.sent.change_at_event.load(Ordering::Relaxed),
                snapshot_events: 500,
                old_n: 3,
                new_n: 3,
                ll_gain_nats: 42.5,
                ..ModelChange::default()
            };
            r.last_change.old_mean[..3].copy_from_slice(&CHANGE_OLD.0);
            r.last_change.old_weight[..3].copy_from_slice(&CHANGE_OLD.1);
            r.last_change.new_mean[..3].copy_from_slice(&CHANGE_NEW.0);
            r.last_change.new_weight[..3].copy_from_slice(&CHANGE_NEW.1);
        }
        self.report_index += 1;
        r.events_in = self.events_in;
        r.decisions = self.decisions;
        let total: f64 = self.classes.iter().map(|c| c.n).sum();
        let l = self.sim.params.channel_width_um;
        let coll = CollectiveLaw::default();
        let mut fits = Vec::new();
        r.n_classes = self.classes.len() as u8;
        for (i, c) in self.classes.iter().enumerate() {
            let m = c.lnk.len().max(1) as f64;
            let mean = c.lnk.iter().sum::<f64>() / m;
            let sd = (c.lnk.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / m).sqrt();
            let mut sorted = c.lnk.clone();
            sorted.sort_by(f64::total_cmp);
            let mut st = ClassStats {
                flags: class_flags::VALID,
                n: c.n as u64,
                weight: c.n / total.max(1.0),
                lnk_mean: mean,
                lnk_sd: sd.max(0.05),
                ..ClassStats::default()
            };
            match sorted.get(sorted.len() / 2) {
                Some(&med) => st.k_direct_median = med.exp(),
                None => st.flags |= class_flags::NO_DIRECT_MEDIAN,
            }
            let fit = c.fit();
            let kk = |s: f64| coll.ln_k(s, l, self.ln_scale).map(f64::exp);
            match fit.and_then(|(s, _, _)| kk(s)) {
                Some(kr) => {
                    let (s, _, se) = fit.unwrap();
                    st.k_running = kr;
                    st.k_ci_lo = kk(s + 1.96 * se).unwrap_or(0.0);
                    match kk(s - 1.96 * se) {
                        Some(hi) => st.k_ci_hi = hi,
                        None => st.flags |= class_flags::CI_HI_UNBOUNDED,
                    }
                }
                None => {
                    // No positive slope (e.g. the outliers): the direct median stands in.
                    st.k_running = st.k_direct_median;
                    st.flags |= class_flags::CI_LO_UNBOUNDED | class_flags::CI_HI_UNBOUNDED;
                }
            }
            r.classes[i] = st;
            self.sent.components.lock().unwrap().push((
                self.id.clone(),
                i as u8,
                st.weight,
                st.lnk_mean,
                st.lnk_sd,
            ));
            fits.push(ClassFit {
                slope_per_um2: fit.map(|f| f.0),
                intercept: fit.map(|f| f.1),
            });
        }
        let q = |p: f64| Some(self.lat.value_at_quantile(p) as f64 / 1e3);
        let target = (self.classes.len() > 2).then_some(2);
        let mut rep = DashboardReport::from_report(&r, l, &fits, (q(0.5), q(0.999)), 0, target);
        if self.announces {
            rep = rep.with_mixture_model(MixtureKind::Deconvolved);
        }
        self.tx.try_send(DashboardUpdate::Report {
            instrument: self.id.clone(),
            report: rep,
        });
    }
}

fn artifacts_dir() -> PathBuf {
    // <target>/debug/deps/<test exe>
    let exe = std::env::current_exe().unwrap();
    let target = exe
        .ancestors()
        .nth(3)
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("target"));
    let d = target.join("test-artifacts");
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A Chromium DevTools session over `--remote-debugging-pipe` (commands on the
/// child's fd 3, answers on its fd 4, NUL-separated JSON). Why not `--dump-dom` with
/// `--virtual-time-budget`: virtual time stands still while a fetch is pending, and
/// the server-sent-event stream never ends, so Chromium never dumps; without a
/// budget it dumps at `load`, before any data has arrived.
struct Cdp {
    child: std::process::Child,
    to: std::io::PipeWriter,
    from: std::io::BufReader<std::io::PipeReader>,
    next_id: u64,
    _profile: tempfile::TempDir,
}

impl Cdp {
    fn launch() -> Cdp {
        let profile = tempfile::tempdir().unwrap();
        let (cmd_r, cmd_w) = std::io::pipe().unwrap();
        let (ans_r, ans_w) = std::io::pipe().unwrap();
        let flags = [
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
            "--hide-scrollbars",
            "--mute-audio",
            "--window-size=1500,1750",
            "--remote-debugging-pipe",
        ];
        // The shell moves our pipes to fds 3 and 4, where Chromium expects them.
        let script = format!(
            "exec {CHROMIUM} {} --user-data-dir=\"$1\" about:blank 3<&0 4>&1 </dev/null >/dev/null",
            flags.join(" ")
        );
        let child = Command::new("sh")
            .args(["-c", &script, "sh"])
            .arg(profile.path())
            .stdin(Stdio::from(cmd_r))
            .stdout(Stdio::from(ans_w))
            .stderr(Stdio::null())
            .spawn()
            .expect("start chromium");
        Cdp {
            child,
            to: cmd_w,
            from: std::io::BufReader::new(ans_r),
            next_id: 0,
            _profile: profile,
        }
    }

    /// Sends a command and returns its `result` (events in between are skipped).
    /// Bounded: a watchdog kills Chromium if no answer comes within 60 s.
    fn call(
        &mut self,
        session: Option<&str>,
        method: &str,
        params: serde_json::Value,
    ) -> serde_json::Value {
        use std::io::{BufRead, Write};
        self.next_id += 1;
        let id = self.next_id;
        let mut msg = serde_json::json!({"id": id, "method": method, "params": params});
        if let Some(s) = session {
            msg["sessionId"] = s.into();
        }
        let mut bytes = serde_json::to_vec(&msg).unwrap();
        bytes.push(0);
        self.to.write_all(&bytes).unwrap();
        let pid = self.child.id();
        let done = Arc::new(AtomicBool::new(false));
        let watchdog = {
            let done = done.clone();
            std::thread::spawn(move || {
                let t0 = Instant::now();
                while !done.load(Ordering::Relaxed) {
                    if t0.elapsed() > Duration::from_secs(60) {
                        let _ = Command::new("kill").arg(pid.to_string()).status();
                        return;
                    }
                    std::thread::sleep(Duration::from_millis(50));
                }
            })
        };
        let answer = loop {
            let mut buf = Vec::new();
            let n = self.from.read_until(0, &mut buf).unwrap();
            assert!(n > 0, "chromium closed the DevTools pipe during {method}");
            buf.pop();
            let v: serde_json::Value = serde_json::from_slice(&buf).unwrap();
            if v["id"].as_u64() == Some(id) {
                break v;
            }
        };
        done.store(true, Ordering::Relaxed);
        watchdog.join().unwrap();
        assert!(
            answer.get("error").is_none(),
            "{method}: {}",
            answer["error"]
        );
        answer["result"].clone()
    }

    fn eval(&mut self, session: &str, expr: &str) -> serde_json::Value {
        let r = self.call(
            Some(session),
            "Runtime.evaluate",
            serde_json::json!({"expression": expr, "returnByValue": true}),
        );
        r["result"]["value"].clone()
    }
}

impl Drop for Cdp {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn base64_decode(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("not base64: {c}"),
    };
    let b: Vec<u8> = s
        .bytes()
        .filter(|&c| c != b'=' && !c.is_ascii_whitespace())
        .map(val)
        .collect();
    let mut out = Vec::with_capacity(b.len() * 3 / 4);
    for ch in b.chunks(4) {
        let n = ch
            .iter()
            .enumerate()
            .fold(0u32, |acc, (i, &v)| acc | (v as u32) << (18 - 6 * i));
        out.extend_from_slice(&n.to_be_bytes()[1..ch.len()]);
    }
    out
}

/// Loads `url`, waits (bounded) until the page is live and has taken `min_deltas`
/// deltas after its snapshot, and returns its DOM and a full-page PNG.
fn load_in_chromium(url: &str, min_deltas: u64, min_panels: u64) -> (String, Vec<u8>) {
    let mut cdp = Cdp::launch();
    let target = cdp.call(None, "Target.createTarget", serde_json::json!({"url": url}));
    let target_id = target["targetId"].as_str().unwrap().to_string();
    let att = cdp.call(
        None,
        "Target.attachToTarget",
        serde_json::json!({"targetId": target_id, "flatten": true}),
    );
    let session = att["sessionId"].as_str().unwrap().to_string();
    let t0 = Instant::now();
    loop {
        let v = cdp.eval(&session, "JSON.stringify({s: document.body ? document.body.dataset.status : null, d: document.body ? +document.body.dataset.deltas : 0, p: document.querySelectorAll('section.panel').length})");
        let v: serde_json::Value = serde_json::from_str(v.as_str().unwrap_or("{}")).unwrap();
        if v["s"] == "live"
            && v["d"].as_u64().unwrap_or(0) >= min_deltas
            && v["p"].as_u64().unwrap_or(0) >= min_panels
        {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "page not live with {min_deltas} deltas after 60 s: {v}"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    // Let one render tick (250 ms) pass after the last delta counted.
    std::thread::sleep(Duration::from_millis(400));
    let dom = cdp
        .eval(&session, "document.documentElement.outerHTML")
        .as_str()
        .unwrap()
        .to_string();
    let shot = cdp.call(
        Some(&session),
        "Page.captureScreenshot",
        serde_json::json!({"format": "png", "captureBeyondViewport": true}),
    );
    let png = base64_decode(shot["data"].as_str().unwrap());
    let _ = cdp.call(None, "Browser.close", serde_json::json!({}));
    (dom, png)
}

/// The `data-*` attribute `name` of the element whose opening tag contains `marker`.
fn attr(dom: &str, marker: &str, name: &str) -> Option<String> {
    let at = dom.find(marker)?;
    let tag_start = dom[..at + 1].rfind('<')?;
    let tag = &dom[tag_start..tag_start + dom[tag_start..].find('>')?];
    let key = format!("{name}=\"");
    let i = tag.find(&key)? + key.len();
    Some(tag[i..i + tag[i..].find('"')?].to_string())
}

/// The HTML of the panel of `instrument` (up to the next panel).
fn panel<'a>(dom: &'a str, instrument: &str) -> &'a str {
    let marker = format!("data-instrument=\"{instrument}\"");
    let at = dom
        .find(&marker)
        .unwrap_or_else(|| panic!("no panel for {instrument} in the DOM"));
    let start = dom[..at].rfind("<section").unwrap();
    let end = dom[at..].find("</section>").map_or(dom.len(), |e| at + e);
    &dom[start..end]
}

fn num(s: Option<String>, what: &str) -> u64 {
    s.unwrap_or_else(|| panic!("{what} missing"))
        .parse()
        .unwrap_or_else(|e| panic!("{what}: {e}"))
}

/// The opening tags (up to `>`) that start with `start`, in order.
fn tags<'a>(html: &'a str, start: &str) -> Vec<&'a str> {
    html.match_indices(start)
        .map(|(i, _)| &html[i..i + html[i..].find('>').unwrap()])
        .collect()
}

/// The attribute `name` of one opening tag.
fn tag_attr(tag: &str, name: &str) -> String {
    let key = format!(" {name}=\"");
    let i = tag
        .find(&key)
        .unwrap_or_else(|| panic!("no {name} in {tag:.200}"))
        + key.len();
    tag[i..i + tag[i..].find('"').unwrap()].to_string()
}

fn tag_f64(tag: &str, name: &str) -> f64 {
    let v = tag_attr(tag, name);
    v.parse().unwrap_or_else(|e| panic!("{name}={v:?}: {e}"))
}

/// `v` to 3 significant digits without trailing zeros (the page's `fmt(v, 3)` for
/// 1e-3 ≤ |v| < 1e5).
fn sig3(v: f64) -> String {
    let decimals = (2 - v.abs().log10().floor() as i32).max(0) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// Standard normal CDF.
fn big_phi(z: f64) -> f64 {
    0.5 * guvsort::population::erfc(-z / std::f64::consts::SQRT_2)
}

/// The histogram of one panel: the bars count the events in range, and every
/// component curve, read back from its drawn path into (ln K, events per bin), has
/// the area of w·N(μ, σ) scaled to the bars: ∫ curve d(ln K) / bin width =
/// w·n·[Φ((hi − μ)/σ) − Φ((lo − μ)/σ)], in closed form, to within the trapezoid
/// rule's error bound and the path's 0.1-px rounding. Returns the curves' (class,
/// weight, mean, sd).
fn check_histogram(p: &str, id: &str, kind: &str, classes: usize) -> Vec<(u8, f64, f64, f64)> {
    let svg = tags(p, "<svg class=\"hist\"");
    assert_eq!(svg.len(), 1, "{id}: one histogram");
    let svg = svg[0];
    assert_eq!(tag_attr(svg, "data-kind"), kind, "{id}: model kind");
    let (lo, hi, bw, ymax) = (
        tag_f64(svg, "data-lo"),
        tag_f64(svg, "data-hi"),
        tag_f64(svg, "data-bin-width"),
        tag_f64(svg, "data-ymax"),
    );
    let n = tag_f64(svg, "data-n");
    let bx: Vec<f64> = tag_attr(svg, "data-box")
        .split(' ')
        .map(|v| v.parse().unwrap())
        .collect();
    let (x0, y0, x1, y1) = (bx[0], bx[1], bx[2], bx[3]);
    assert!(n > 0.0 && hi > lo && bw > 0.0 && ymax > 0.0, "{svg}");
    assert!(
        (bw * 48.0 - (hi - lo)).abs() < 1e-9,
        "48 bins over the range"
    );
    // Bars: every event in range counted once.
    let in_range: f64 = tags(p, "<rect class=\"bar\"")
        .iter()
        .map(|t| tag_f64(t, "data-count"))
        .sum();
    assert_eq!(in_range, tag_f64(svg, "data-in-range"), "{id}: bar counts");
    assert!(in_range <= n && in_range > 0.0, "{id}: {in_range} of {n}");
    let curves = tags(p, "<path class=\"component\"");
    assert_eq!(curves.len(), classes, "{id}: a component curve per class");
    let mut out = Vec::new();
    for c in curves {
        assert_eq!(tag_attr(c, "data-kind"), kind);
        let (w, mu, sd) = (
            tag_f64(c, "data-weight"),
            tag_f64(c, "data-mean"),
            tag_f64(c, "data-sd"),
        );
        let pts: Vec<(f64, f64)> = tag_attr(c, "d")
            .split(['M', 'L'])
            .filter(|s| !s.is_empty())
            .map(|xy| {
                let (px, py) = xy.split_once(',').unwrap();
                let (px, py): (f64, f64) = (px.parse().unwrap(), py.parse().unwrap());
                (
                    lo + (px - x0) / (x1 - x0) * (hi - lo),
                    (y1 - py) / (y1 - y0) * ymax,
                )
            })
            .collect();
        assert_eq!(
            pts.len(),
            161,
            "{id}: the curve spans the range in 160 steps"
        );
        let area: f64 = pts
            .windows(2)
            .map(|s| (s[1].0 - s[0].0) * (s[0].1 + s[1].1) / 2.0)
            .sum();
        let want = w * n * (big_phi((hi - mu) / sd) - big_phi((lo - mu) / sd));
        // Bounds (in events): trapezoid (b − a)·h²/12·max|f''| with max|f''| =
        // peak/σ² of a normal of height `peak`; y rounded to 0.05 px over the range;
        // x rounded to 0.05 px, which moves the sum by at most δx·(total variation
        // + end values) ≤ δx·4·peak for one bump; erfc's 1.2e-7.
        let peak = w * n * bw / (sd * (2.0 * std::f64::consts::PI).sqrt());
        let h = (hi - lo) / 160.0;
        let tol = ((hi - lo) * h * h / 12.0 * peak / (sd * sd)
            + 0.05 * ymax / (y1 - y0) * (hi - lo)
            + 0.05 * (hi - lo) / (x1 - x0) * 4.0 * peak)
            / bw
            + 1e-6 * want.max(1.0);
        assert!(
            (area / bw - want).abs() <= tol,
            "{id}: class curve w {w} μ {mu} σ {sd}: area {} events against {want} (±{tol})",
            area / bw
        );
        assert!(
            tol < 0.1 * w * n,
            "{id}: the bound ({tol}) is tight enough to fail for a 10 % error of the scale (w·n = {})",
            w * n
        );
        out.push((tag_attr(c, "data-class").parse().unwrap(), w, mu, sd));
    }
    out
}

#[test]
fn dashboard_in_headless_chromium() {
    if !Path::new(CHROMIUM).exists() {
        assert!(
            std::env::var_os("CI").is_none(),
            "{CHROMIUM} is missing and CI is set: install chromium"
        );
        println!("SKIPPED: {CHROMIUM} not installed");
        return;
    }
    let (tx, feed) = dashboard_channel(1024);
    let cfg = DashboardConfig {
        addr: "127.0.0.1:0".parse().unwrap(),
        title: "guvsort · test bench".into(),
        ..DashboardConfig::default()
    };
    let server = DashboardServer::start(cfg, feed).unwrap();
    let url = format!("http://{}/", server.local_addr());
    assert!(server.local_addr().ip().is_loopback());

    let stop = Arc::new(AtomicBool::new(false));
    let sent = Arc::new(Sent::default());
    let feeders: Vec<_> = [("rtdc-A mixed", Scene::Mixed), ("rtdc-B dopc", Scene::Dopc)]
        .into_iter()
        .map(|(id, scene)| {
            let (tx, stop, sent) = (tx.clone(), stop.clone(), sent.clone());
            std::thread::spawn(move || {
                let mut f = Feeder::new(id, scene, tx, sent);
                while !stop.load(Ordering::Relaxed) {
                    f.pass(&stop);
                }
            })
        })
        .collect();

    // Wait (bounded) until both instruments have sent reports with fits, so the
    // page's first snapshot already has classes; the feed keeps running meanwhile.
    let snap_url = format!("{url}api/snapshot");
    let t0 = Instant::now();
    loop {
        let body = http_get(&snap_url);
        if body.matches("\"fit_slope_per_um2\":").count() >= 5
            && body.contains("rtdc-B dopc")
            && body.contains("\"history\":[{")
            && body.contains("\"model_change\":{")
        {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "no reports reached the dashboard: {body:.300}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }

    let (dom, png) = load_in_chromium(&url, 4, 2);
    let shot = artifacts_dir().join("dashboard.png");
    std::fs::write(&shot, &png).unwrap();
    stop.store(true, Ordering::Relaxed);
    for f in feeders {
        f.join().unwrap();
    }
    server.stop().unwrap();
    std::fs::write(artifacts_dir().join("dashboard-dom.html"), &dom).unwrap();

    assert_eq!(
        attr(&dom, "<body", "data-status").as_deref(),
        Some("live"),
        "the page connected to the event stream"
    );
    let deltas = num(attr(&dom, "<body", "data-deltas"), "data-deltas");
    assert!(
        deltas >= 1,
        "the page received live deltas after its snapshot ({deltas})"
    );
    for (id, classes) in [("rtdc-A mixed", 3usize), ("rtdc-B dopc", 2)] {
        let p = panel(&dom, id);
        let m = &format!("data-instrument=\"{id}\"");
        assert_eq!(
            num(attr(p, m, "data-classes"), "data-classes") as usize,
            classes,
            "{id}: classes in the panel"
        );
        let first = num(attr(p, m, "data-first-events-in"), "first events in");
        let now = num(attr(p, m, "data-events-in"), "events in");
        assert!(
            now > first,
            "{id}: counters advanced while the page was open ({first} -> {now})"
        );
        assert!(num(attr(p, m, "data-points"), "points") > 0);
        assert_eq!(
            p.matches("class=\"fit\"").count(),
            classes,
            "{id}: a collective fit line per class"
        );
        assert_eq!(
            p.matches("class=\"component\"").count(),
            classes,
            "{id}: a mixture component per class"
        );
        assert_eq!(
            p.matches("class=\"kline\"").count(),
            classes,
            "{id}: a running-K line per class"
        );
        assert_eq!(
            num(
                attr(p, "<svg class=\"scatter\"", "data-classes"),
                "scatter classes"
            ) as usize,
            classes
        );
        assert!(
            p.matches("<circle").count() > 50,
            "{id}: scatter points drawn"
        );
        assert!(
            p.contains("data-reason=\"SORT\""),
            "{id}: decision rates by reason"
        );
        assert!(p.contains("law validity"), "{id}: the validity box");
        // The histogram: measured values in the bars, the components over them, each
        // one exactly as some report of this instrument sent it.
        let mixed = classes == 3;
        let kind = if mixed { "deconvolved" } else { "unknown" };
        let curves = check_histogram(p, id, kind, classes);
        let sent_now = sent.components.lock().unwrap();
        for (class, w, mu, sd) in curves {
            assert!(
                sent_now
                    .iter()
                    .any(|s| s.0 == id && s.1 == class && (s.2, s.3, s.4) == (w, mu, sd)),
                "{id}: class {class} curve (w {w}, μ {mu}, σ {sd}) is not from a sent report"
            );
        }
        drop(sent_now);
        assert!(
            p.contains("bars: measured ln K"),
            "{id}: the bars are measured values"
        );
        let label = if mixed {
            "curves: deconvolved component (population spread)"
        } else {
            "curves: mixture component (model kind not reported)"
        };
        assert!(p.contains(label), "{id}: {label}");
        // Model changes: the mixed instrument's one, on each of its four time axes at
        // the history point of the report that announced it; none for the other.
        let changes = if mixed { 1 } else { 0 };
        assert_eq!(
            num(attr(p, m, "data-model-changes"), "model changes"),
            changes
        );
        assert_eq!(num(attr(p, m, "data-change-markers"), "markers"), changes);
        let marks = tags(p, "<g class=\"model-change\"");
        assert_eq!(
            marks.len() as u64,
            4 * changes,
            "{id}: a marker per time axis"
        );
        let at = sent.change_at_event.load(Ordering::Relaxed);
        let t = sent.change_time_ns.load(Ordering::Relaxed) as f64 * 1e-9;
        for mk in &marks {
            assert_eq!(tag_attr(mk, "data-total"), "1");
            assert_eq!(tag_attr(mk, "data-at-event"), at.to_string());
            assert_eq!(
                tag_f64(mk, "data-time"),
                t,
                "{id}: at the announcing report"
            );
            let tip = tag_attr(mk, "data-tip");
            assert!(
                tip.contains(&format!("model change #1 at event {at}")),
                "{tip}"
            );
            for j in 0..3 {
                let line = format!(
                    "class {j}: ln K {} → {} (K {} → {} N/m)",
                    CHANGE_OLD.0[j],
                    CHANGE_NEW.0[j],
                    sig3(CHANGE_OLD.0[j].exp()),
                    sig3(CHANGE_NEW.0[j].exp())
                );
                assert!(tip.contains(&line), "{id}: {line:?} in {tip:?}");
            }
            assert!(tip.contains("gain 42.5 nats"), "{tip}");
        }
        if mixed {
            assert!(p.contains("<b>1</b> mixture-model change adopted"), "{id}");
        } else {
            assert!(p.contains("no mixture-model change adopted"), "{id}");
        }
    }
    assert!(panel(&dom, "rtdc-A mixed").contains("data-reason=\"NOT_TARGET\""));
    assert!(
        png.starts_with(b"\x89PNG") && png.len() > 20_000,
        "screenshot {} looks empty",
        shot.display()
    );
    println!("screenshot: {}", shot.display());
}

/// The page served by `guvsort serve` itself (`[dashboard] http`), fed in-process by
/// the real sorter while `client::replay` streams a simulated mixed scene into it over
/// iceoryx2: the page shows the sorter's three classes with their fit lines and
/// mixture components, and its counters advance while it is open.
#[cfg(feature = "iceoryx2")]
#[test]
fn serve_dashboard_in_headless_chromium() {
    use guvsort::client::{self, Client, ClientTransport, Rate, ReplayOptions};
    use guvsort::mixture::Components;
    use guvsort::service::config::{SorterConfig, TransportKind, WaitMode};
    use guvsort::service::serve::{self, ServeOptions};
    if !Path::new(CHROMIUM).exists() {
        assert!(
            std::env::var_os("CI").is_none(),
            "{CHROMIUM} is missing and CI is set: install chromium"
        );
        println!("SKIPPED: {CHROMIUM} not installed");
        return;
    }
    let prefix = format!(
        "guvsort-test/{}-serve_dashboard_in_headless_chromium",
        std::process::id()
    );
    let instrument = "dash1";
    let mut cfg = SorterConfig {
        instrument: instrument.into(),
        ..SorterConfig::default()
    };
    cfg.transport.service_prefix = prefix.clone();
    cfg.transport.input = TransportKind::Iceoryx2;
    cfg.transport.wait = WaitMode::Busy;
    cfg.transport.decisions = vec![TransportKind::Iceoryx2];
    cfg.mixture.components = Components::Fixed(3);
    cfg.warmup.events = 300;
    cfg.warmup.background = false;
    cfg.refit.enabled = false;
    cfg.policy.deadline_us = 0;
    cfg.population.report_interval_ms = 250;
    cfg.dashboard.http = Some("127.0.0.1:0".into());
    cfg.dashboard.events_every = 2;
    let stop = Arc::new(AtomicBool::new(false));
    let (addr_tx, addr_rx) = crossbeam_channel::bounded(1);
    let server = {
        let (cfg, stop) = (cfg.clone(), stop.clone());
        std::thread::spawn(move || {
            serve::serve(
                &cfg,
                ServeOptions {
                    stop: Some(stop),
                    dashboard_addr: Some(addr_tx),
                    ..ServeOptions::default()
                },
            )
        })
    };
    let addr: std::net::SocketAddr = addr_rx
        .recv_timeout(Duration::from_secs(60))
        .expect("the dashboard listens");
    assert!(addr.ip().is_loopback());
    let url = format!("http://{addr}/");
    // The acquisition side: a bounded replay (600 events × 12 at 400 events/s).
    let replayer = {
        let prefix = prefix.clone();
        std::thread::spawn(move || {
            let sim = simulate(Scene::Mixed, 600, 2);
            let contours: Vec<_> = sim.events.iter().map(|e| e.contour.clone()).collect();
            let c = Client::open(
                ClientTransport::Iceoryx2,
                guvsort::transport::ServiceNames::new(&prefix, instrument).unwrap(),
            )
            .unwrap();
            let mut feeder = c.feeder(true).unwrap();
            let mut decisions = c.decisions().unwrap();
            feeder.wait_for_sorter(Duration::from_secs(60)).unwrap();
            let info = client::measurement_info(1, &sim.meta, instrument);
            client::replay(
                &contours,
                &info,
                &mut feeder,
                &mut decisions,
                &ReplayOptions {
                    rate: Rate::Hz(400.0),
                    loops: 12,
                    measurement_id: 1,
                    drain_timeout: Duration::from_secs(2),
                },
            )
            .unwrap()
        })
    };
    // Bounded wait until the sorter has its 3-class model and fit lines on the page's
    // state, so the page's first snapshot already has classes.
    let snap_url = format!("{url}api/snapshot");
    let t0 = Instant::now();
    loop {
        let body = http_get(&snap_url);
        if body.matches("\"fit_slope_per_um2\":").count()
            - body.matches("\"fit_slope_per_um2\":null").count()
            >= 3
            && body.contains("\"history\":[{")
        {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(90),
            "no 3-class reports with fits reached the dashboard: {body:.400}"
        );
        assert!(
            !replayer.is_finished(),
            "the replay ended before the dashboard had classes"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let (dom, png) = load_in_chromium(&url, 4, 1);
    let shot = artifacts_dir().join("serve-dashboard.png");
    std::fs::write(&shot, &png).unwrap();
    std::fs::write(artifacts_dir().join("serve-dashboard-dom.html"), &dom).unwrap();
    let replay = replayer.join().unwrap();
    stop.store(true, Ordering::Relaxed);
    let summary = server.join().unwrap().unwrap();

    assert_eq!(attr(&dom, "<body", "data-status").as_deref(), Some("live"));
    let p = panel(&dom, instrument);
    let m = &format!("data-instrument=\"{instrument}\"");
    assert_eq!(
        num(attr(p, m, "data-classes"), "data-classes"),
        3,
        "the sorter's three classes"
    );
    let first = num(attr(p, m, "data-first-events-in"), "first events in");
    let now = num(attr(p, m, "data-events-in"), "events in");
    assert!(
        now > first,
        "counters advanced while the page was open ({first} -> {now})"
    );
    assert!(
        now <= summary.counters.events_in && now <= replay.sent,
        "the page counts what the sorter got ({now} of {})",
        summary.counters.events_in
    );
    assert_eq!(
        p.matches("class=\"fit\"").count(),
        3,
        "a fit line per class"
    );
    assert_eq!(
        p.matches("class=\"component\"").count(),
        3,
        "a mixture component per class"
    );
    // The sorter's default model is deconvolved and the serve process says so; the
    // refit is off, so no model change.
    check_histogram(p, instrument, "deconvolved", 3);
    assert!(p.contains("curves: deconvolved component (population spread)"));
    assert_eq!(num(attr(p, m, "data-model-changes"), "model changes"), 0);
    assert_eq!(p.matches("class=\"model-change\"").count(), 0);
    assert!(p.matches("<circle").count() > 50, "scatter points drawn");
    assert!(
        p.contains("data-reason=\"SORT\""),
        "decision rates by reason"
    );
    assert!(
        png.starts_with(b"\x89PNG") && png.len() > 20_000,
        "screenshot {} looks empty",
        shot.display()
    );
    println!("screenshot: {}", shot.display());
}

/// Minimal HTTP/1.1 GET on loopback (no client dependency), bounded by timeouts.
fn http_get(url: &str) -> String {
    use std::io::{Read, Write};
    let rest = url.strip_prefix("http://").unwrap();
    let (host, path) = rest.split_at(rest.find('/').unwrap());
    let mut s = std::net::TcpStream::connect(host).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut out = String::new();
    s.read_to_string(&mut out).unwrap();
    out
}
