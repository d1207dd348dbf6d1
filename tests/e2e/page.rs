//! The operators' live page through grip-router's gateway, in a real
//! headless browser (Debian's chromium, driven by tests/browser/cdp.py):
//! three robots as separate service processes, every one a Zenoh client of
//! the router. The page refuses to show anything without the token; with
//! it, the registry's ice entry appears while the page is open; and once
//! the fleet is frozen, each robot's alpha and trace P on the page equal
//! `grip query --json` to the digits the page shows. A click on the map
//! sends a robot a goal through the gateway, which its planner receives.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use crate::ports::{reserve_port, ReservedPort};
use grip_proto::msg::{EstimatorState, RegistryEntry};
use grip_testkit::bins::bin;
use grip_testkit::children::{log_tails, Children};
use grip_testkit::repo;
use grip_world::{Region, RobotSpec, Scenario};
use serde_json::{json, Value};
use std::ffi::OsStr;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::time::{Duration, Instant};

const FLEET: &str = "page";
const TOKEN: &str = "e2e-page-token-0123456789abcdef";
const ROBOTS: [&str; 3] = ["robot-a", "robot-b", "robot-c"];

fn scenario() -> Scenario {
    let mut s = Scenario::demo();
    s.name = "page".into();
    s.regions = vec![Region::rect("ice", 0.08, [5.0, -20.0], [40.0, 20.0])];
    s.obstacles.clear();
    let line = |y: f64| (1..=8).map(|i| [3.0 * i as f64, y + if i % 2 == 0 { 1.0 } else { -1.0 }]).collect::<Vec<_>>();
    s.robots = ROBOTS
        .iter()
        .enumerate()
        .map(|(i, name)| RobotSpec {
            name: (*name).into(),
            start: [0.0, 5.0 * i as f64, 0.0],
            waypoints: line(5.0 * i as f64),
            start_delay: 2.0 * i as f64,
            payload: 0.0,
        })
        .collect();
    s
}

/// The browser, one command a line (cdp.py --serve).
struct Browser {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Browser {
    fn start() -> Self {
        let mut child = Command::new("python3")
            .arg(repo().join("tests/browser/cdp.py"))
            .args(["--serve", "--size", "1500x1000"])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("python3 tests/browser/cdp.py");
        let (stdin, stdout) = (child.stdin.take().unwrap(), BufReader::new(child.stdout.take().unwrap()));
        Browser { child, stdin, stdout }
    }

    fn call(&mut self, command: Value) -> Value {
        writeln!(self.stdin, "{command}").unwrap();
        let mut line = String::new();
        self.stdout.read_line(&mut line).unwrap();
        let answer: Value = serde_json::from_str(&line).unwrap_or_else(|e| {
            panic!("the browser driver answered {line:?} to {command} ({e}); is chromium installed? (apt-get install chromium)")
        });
        assert!(answer.get("error").is_none(), "{command}: {answer}");
        answer
    }

    fn open(&mut self, url: &str) {
        self.call(json!({ "open": url }));
    }

    /// Waits until `expression` holds on the page; false after `timeout`.
    fn until(&mut self, expression: &str, timeout: Duration) -> Result<(), String> {
        let answer = self.call(json!({ "until": expression, "timeout": timeout.as_secs_f64() }));
        if answer["ok"] == true {
            Ok(())
        } else {
            Err(answer["shown"].as_str().unwrap_or_default().to_owned())
        }
    }

    fn read(&mut self, expression: &str) -> Value {
        self.call(json!({ "read": expression }))["value"].clone()
    }
}

struct Fleet {
    /// First, so it drops first: its children die, and on a failure print
    /// their logs, while `dir` still holds them.
    procs: Children,
    dir: tempfile::TempDir,
    /// The router's Zenoh port and the gateway's HTTP port.
    ports: [ReservedPort; 2],
}

impl Fleet {
    fn client_config(&self) -> PathBuf {
        self.dir.path().join("client.json5")
    }

    fn spawn(&mut self, exe: impl AsRef<OsStr>, name: &str, args: &[String]) {
        let args = [vec!["--fleet".to_owned(), FLEET.to_owned()], args.to_vec()].concat();
        self.procs.spawn(self.dir.path(), name, exe, &args);
    }

    fn service(&mut self, exe: impl AsRef<OsStr>, name: &str, args: &[String]) {
        let config = vec!["--zenoh-config".to_owned(), self.client_config().display().to_string()];
        self.spawn(exe, name, &[config, args.to_vec()].concat());
    }

    fn logs(&self) -> String {
        log_tails(self.dir.path(), &["router", "registry", "estimator", "ingest", "planner", "plant"], 10)
    }

    /// `grip ARGS --json` against this fleet, as an operator's client.
    fn grip_json(&self, args: &[&str]) -> Value {
        let out = Command::new(bin("grip"))
            .args(args)
            .args(["--json", "--fleet", FLEET, "--zenoh-config"])
            .arg(self.client_config())
            .output()
            .unwrap();
        assert!(out.status.success(), "grip {args:?}: {}\n{}", String::from_utf8_lossy(&out.stderr), self.logs());
        serde_json::from_slice(&out.stdout).unwrap()
    }

    fn page(&self) -> String {
        format!("http://127.0.0.1:{}/", self.ports[1].port)
    }
}

/// The status code of a plain GET to the gateway.
fn http_status(port: u16, path: &str) -> u16 {
    let mut stream = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
    write!(stream, "GET {path} HTTP/1.0\r\nHost: gateway\r\n\r\n").unwrap();
    let mut response = String::new();
    stream.read_to_string(&mut response).unwrap();
    response.split_whitespace().nth(1).and_then(|c| c.parse().ok()).unwrap_or(0)
}

/// Whether `shown` (a number as the page prints it, `digits` significant)
/// is `value` rounded to those digits.
fn shows(shown: &str, value: f64, digits: i32) -> bool {
    let Ok(v) = shown.trim().parse::<f64>() else { return false };
    let unit = 10f64.powi(value.abs().log10().floor() as i32 - (digits - 1));
    (v - value).abs() <= 0.5 * unit * (1.0 + 1e-9)
}

/// Where the page's row for a robot does not show what `grip query` says.
fn differences(st: &EstimatorState, row: &Value) -> Vec<String> {
    let mut out = Vec::new();
    let alpha: Vec<&str> = row["alpha"].as_array().map(|a| a.iter().filter_map(|v| v.as_str()).collect()).unwrap_or_default();
    if alpha.len() != st.alpha.len() {
        out.push(format!("{}: the page shows {} coefficients, grip query {}", st.robot, alpha.len(), st.alpha.len()));
    }
    for (text, value) in alpha.iter().zip(&st.alpha) {
        if !shows(text, *value, 4) {
            out.push(format!("{}: the page shows alpha {text}, grip query {value}", st.robot));
        }
    }
    let trace = row["trace_p"].as_str().unwrap_or_default();
    if !shows(trace, st.covariance_trace, 3) {
        out.push(format!("{}: the page shows trace P {trace}, grip query {}", st.robot, st.covariance_trace));
    }
    out
}

const ROWS_WITH_ESTIMATES: &str = r#"["robot-a","robot-b","robot-c"].every(r => {
    const seq = document.querySelector(`#robots tr[data-robot="${r}"] [data-field="seq"]`);
    return seq && seq.textContent !== ""; })"#;

const READ_ROBOTS: &str = r#"Object.fromEntries([...document.querySelectorAll('#robots tbody tr')].map(row => [row.dataset.robot, {
    seq: row.querySelector('[data-field="seq"]').textContent,
    alpha: [...row.querySelectorAll("[data-alpha]")].map(s => s.textContent),
    trace_p: row.querySelector('[data-field="trace_p"]').textContent }]))"#;

#[test]
fn the_live_page_shows_the_fleet_through_the_router_only_with_the_token() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("model");
    let checkpoint = grip::fleet::embedded_model().unwrap();
    checkpoint.save(&model).unwrap();
    let scenario_path = dir.path().join("scenario.json");
    std::fs::write(&scenario_path, serde_json::to_string(&scenario()).unwrap()).unwrap();
    let token_file = dir.path().join("token");
    std::fs::write(&token_file, format!("{TOKEN}\n")).unwrap();
    let mut fleet = Fleet { dir, ports: [reserve_port(), reserve_port()], procs: Children::default() };
    let router = format!("tcp/127.0.0.1:{}", fleet.ports[0].port);
    // As the deployment renders them: a client keeps trying a router that is not up yet.
    let client = json!({
        "mode": "client",
        "connect": { "endpoints": [router], "exit_on_failure": false, "timeout_ms": -1,
                     "retry": { "period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2 } },
        "scouting": { "multicast": { "enabled": false } },
    });
    std::fs::write(fleet.client_config(), client.to_string()).unwrap();

    let s = |v: &str| v.to_owned();
    let path = |p: &Path| p.display().to_string();
    let robots: Vec<String> = ROBOTS.iter().flat_map(|r| [s("--robot"), s(r)]).collect();
    let rest = format!("127.0.0.1:{}", fleet.ports[1].port);
    fleet.spawn(
        bin("grip-router"),
        "router",
        &[s("--listen"), router.clone(), s("--rest"), rest, s("--rest-token-file"), path(&token_file)],
    );
    let db = path(&fleet.dir.path().join("registry.redb"));
    fleet.service(bin("grip-registry"), "registry", &[s("--db"), db, s("--model"), checkpoint.id().to_string()]);
    fleet.service(bin("grip-estimator"), "estimator", &[vec![s("--model"), path(&model)], robots.clone()].concat());
    fleet.service(bin("grip-ingest"), "ingest", &robots);
    let planner_args = [vec![s("--model"), path(&model), s("--scenario"), path(&scenario_path)], robots.clone()].concat();
    fleet.service(bin("grip-planner"), "planner", &planner_args);

    let mut browser = Browser::start();
    // Without the token the page asks for it and its stream is refused.
    browser.open(&fleet.page());
    let minute = Duration::from_secs(60);
    browser
        .until(r#"!document.getElementById("login").hidden"#, minute)
        .unwrap_or_else(|shown| panic!("no token prompt:\n{shown}\n{}", fleet.logs()));
    assert_eq!(browser.read(r#"document.getElementById("link").textContent"#), "token required");
    for refused in ["/events", "/metrics", "/grip/page/robot-a/state"] {
        assert_eq!(http_status(fleet.ports[1].port, refused), 401, "{refused} without the token");
    }

    // With it: every service's health, before any robot has moved.
    browser.open(&format!("{}#token={TOKEN}", fleet.page()));
    let services = r#"["router","registry","estimator","ingest","planner"].every(s =>
        [...document.querySelectorAll('#services tbody tr')].some(r => r.dataset.service.startsWith(s + "/") && r.textContent.includes("ok")))"#;
    browser.until(services, minute).unwrap_or_else(|shown| panic!("the services never showed:\n{shown}\n{}", fleet.logs()));
    assert_eq!(browser.read(r#"document.querySelectorAll('#entries tbody tr').length"#), 0, "no robot has driven yet");

    // The robots drive; the ice entry appears on the open page when the
    // registry creates it.
    fleet.service(bin("grip-plant"), "plant", &[s("--scenario"), path(&scenario_path)]);
    let ice = r#"document.querySelector('#entries tr[data-terrain="ice"]')"#;
    browser
        .until(&format!("{ice} && {ROWS_WITH_ESTIMATES}"), Duration::from_secs(120))
        .unwrap_or_else(|shown| panic!("no ice entry or no estimates on the page:\n{shown}\n{}", fleet.logs()));
    let entries: Vec<RegistryEntry> = serde_json::from_value(fleet.grip_json(&["registry", "list"])).unwrap();
    let ice_entry = entries.iter().find(|e| e.terrain == "ice").expect("grip registry list has no ice entry");
    let shown_trace = browser.read(&format!(r#"{ice}.querySelector('[data-field="trace_p"]').textContent"#));
    assert!(ice_entry.revision >= 1 && shown_trace.as_str().is_some_and(|t| t.parse::<f64>().is_ok()), "{shown_trace}");

    // Freeze the fleet: no odometry, so no estimate moves. Then the page
    // and `grip query` must agree, robot by robot.
    fleet.procs.kill9("plant");
    let deadline = Instant::now() + minute;
    let mut last_difference = String::new();
    loop {
        let states: Vec<EstimatorState> = ROBOTS.iter().map(|r| serde_json::from_value(fleet.grip_json(&["query", r])).unwrap()).collect();
        let seqs: serde_json::Map<String, Value> =
            states.iter().map(|st| (st.robot.clone(), json!(st.last_seq.map(|q| q.to_string()).unwrap_or_default()))).collect();
        let same_seq = format!(
            r#"Object.entries({}).every(([r, seq]) => {{
                const cell = document.querySelector(`#robots tr[data-robot="${{r}}"] [data-field="seq"]`);
                return cell && cell.textContent === seq; }})"#,
            Value::Object(seqs)
        );
        if browser.until(&same_seq, Duration::from_secs(5)).is_ok() {
            let shown = browser.read(READ_ROBOTS);
            let differences: Vec<String> = states.iter().flat_map(|st| differences(st, &shown[&st.robot])).collect();
            // Nothing moved in between: the query still says the same.
            let again: Vec<Option<u64>> =
                ROBOTS.iter().map(|r| serde_json::from_value::<EstimatorState>(fleet.grip_json(&["query", r])).unwrap().last_seq).collect();
            let unmoved = again == states.iter().map(|st| st.last_seq).collect::<Vec<_>>();
            if unmoved && differences.is_empty() {
                break;
            }
            last_difference = differences.join("\n");
        }
        assert!(Instant::now() < deadline, "the page never agreed with grip query:\n{last_difference}\n{}", browser.read(READ_ROBOTS));
    }

    // The screenshot docs/operators.md shows (docs/scripts/operators-page.sh
    // runs this test with GRIP_PAGE_SCREENSHOT=docs/img/operators_page.png).
    let screenshot = std::env::var_os("GRIP_PAGE_SCREENSHOT").map_or_else(|| fleet.dir.path().join("page.png"), PathBuf::from);
    browser.call(json!({ "screenshot": screenshot }));
    let png = std::fs::read(&screenshot).unwrap();
    assert!(png.starts_with(b"\x89PNG") && png.len() > 10_000, "{} is no screenshot", screenshot.display());

    // A goal from a click on the map: robot-b chosen, a click three
    // quarters across; the gateway publishes it and the planner counts it.
    let received = r#"((fleet.services["planner/planner"] || {}).counters || {})["goal.received"] || 0"#;
    let before = browser.read(received).as_u64().unwrap_or(0);
    let click = r#"(() => {
        const select = document.getElementById('goal-robot');
        if (![...select.options].some(o => o.value === 'robot-b')) return false;
        select.value = 'robot-b';
        const map = document.getElementById('map');
        const r = map.getBoundingClientRect();
        // The view the click is read in (a new plan may move the map later).
        const view = { ...mapView, width: map.width };
        map.dispatchEvent(new MouseEvent('click', { clientX: r.left + 0.75 * r.width, clientY: r.top + 0.5 * r.height, bubbles: true }));
        return view; })()"#;
    let view = browser.read(click);
    assert!(view.is_object(), "no robot-b to choose on the page: {view}");
    browser
        .until(r#"document.getElementById('goal-status').textContent.startsWith('goal (')"#, minute)
        .unwrap_or_else(|shown| panic!("the goal was not sent:\n{shown}\n{}", fleet.logs()));
    // Three quarters across, half-way down: a quarter of the canvas east
    // of the centre the map had then, on its centre line (to the centimetre
    // the page rounds to).
    let sent = browser.read("goalsSent['robot-b']");
    let (cx, cy, scale, width) =
        (view["cx"].as_f64().unwrap(), view["cy"].as_f64().unwrap(), view["scale"].as_f64().unwrap(), view["width"].as_f64().unwrap());
    let (x, y) = (sent[0].as_f64().unwrap_or(f64::NAN), sent[1].as_f64().unwrap_or(f64::NAN));
    let east = cx + 0.25 * width / scale;
    assert!(
        (x - east).abs() < 0.011 + 1.0 / scale && (y - cy).abs() < 0.011 + 1.0 / scale,
        "the goal {sent} is not where the map was clicked: {view}"
    );
    browser
        .until(&format!("{received} > {before}"), minute)
        .unwrap_or_else(|shown| panic!("the planner never received the page's goal {sent}:\n{shown}\n{}", fleet.logs()));
    assert!(fleet.procs.dead().len() == 1, "only the plant was stopped: {:?}\n{}", fleet.procs.dead(), fleet.logs());
}

#[test]
fn the_page_shows_a_number_to_the_digits_it_prints() {
    assert!(shows("0.1235", 0.123_456, 4) && shows("-2.500", -2.5, 4) && shows("1.23e-5", 1.234e-5, 3));
    assert!(!shows("0.1234", 0.123_456, 4) && !shows("nan", 1.0, 3) && !shows("1.24e-5", 1.234e-5, 3));
}
