//! `examples/slurm/array.sh` on a real one-node Slurm cluster: this test installs Debian's
//! `slurmctld slurmd slurm-client munge`, starts munged, slurmctld and slurmd itself (no
//! systemd; foreground processes it owns), and checks that
//!
//! 1. a 4-task array merges by itself into CSVs byte-identical to a single `bgn run`, that
//!    `--cpus-per-task` sets bgn's threads and extra arguments reach `bgn run`, and that
//!    resubmitting the same sweep skips the complete shards and merges nothing again;
//! 2. a second array whose tasks are stopped mid-run (SIGINT to the batch shell, SIGTERM to
//!    every process, a requeue of a running task) and requeued with `scontrol requeue`
//!    resumes them, appends to their logs, and merges once, by itself, to the same CSVs.
//!
//! Everything is undone afterwards (jobs cancelled, daemons killed by pid, the packages this
//! test installed purged, its temporary directory removed), also when it fails. It needs root
//! and apt-get (Debian 12); without them it skips with a message, except under `CI=true`,
//! where it fails.

use std::collections::BTreeSet;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::thread::sleep;
use std::time::{Duration, Instant};

const PACKAGES: [&str; 4] = ["slurmctld", "slurmd", "slurm-client", "munge"];

/// CSVs that must be byte-identical between the merged shards and a single run.
const CSVS: [&str; 4] = [
    "summary.csv",
    "timeseries.csv",
    "final_polygons.csv",
    "snapshots.csv",
];

/// 48 curves at J = 128 with a small time step (lambda = 0.008): one of 4 shards takes about
/// five seconds on one thread (a requeue must come while a task runs; at lambda = 0.02 a
/// shard took 2 s on a quiet machine, and task 3 finished before Slurm requeued it), with
/// an output time every 1/40 of the run (where a stop takes effect).
const SWEEP: &str = r#"
t_end = 0.1
lambda = 0.008
output_every = 0.0025
backend = "cpu"

[[curves]]
shape = "flower"
radius = 1.0
petals = [3, 5]
amplitude = { from = 0.0, to = 0.2, count = 8 }
nodes = 128

[[curves]]
shape = "star"
seed = { from = 0, count = 32 }
modes = 4
amplitude = 0.2
nodes = 128
"#;

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/slurm/array.sh")
}

fn bgn() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_bgn"))
}

/// Skips the test with a message, or fails it under CI=true.
fn skip(why: &str) {
    if std::env::var("CI").is_ok_and(|v| v == "true") {
        panic!("tests/slurm.rs cannot run here (CI=true, so this is a failure): {why}");
    }
    eprintln!("SKIPPED tests/slurm.rs: {why}");
}

fn output(cmd: &mut Command) -> Output {
    let shown = format!("{cmd:?}");
    cmd.output()
        .unwrap_or_else(|e| panic!("running {shown}: {e}"))
}

/// Runs a command; panics with its output unless it succeeds; returns its stdout.
fn run(cmd: &mut Command) -> String {
    let shown = format!("{cmd:?}");
    let out = output(cmd);
    assert!(
        out.status.success(),
        "{shown} failed ({}):\n{}{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn installed_packages() -> BTreeSet<String> {
    let out =
        output(Command::new("dpkg-query").args(["-W", "-f", "${db:Status-Abbrev} ${Package}\n"]));
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.strip_prefix("ii "))
        .map(|p| p.trim().to_string())
        .collect()
}

fn apt_get(args: &[&str]) -> Output {
    output(
        Command::new("apt-get")
            .args(args)
            .env("DEBIAN_FRONTEND", "noninteractive"),
    )
}

/// Polls `ok` every 100 ms until it holds; panics after `timeout` with `what`.
fn wait_for(what: &str, timeout: Duration, mut ok: impl FnMut() -> bool) {
    let start = Instant::now();
    while !ok() {
        assert!(
            start.elapsed() < timeout,
            "timed out after {timeout:?} waiting for {what}"
        );
        sleep(Duration::from_millis(100));
    }
}

/// The cluster and everything the test installed or started; dropping it undoes all of it.
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
    /// Packages this test installed (purged on drop).
    installed: Vec<String>,
    daemons: Vec<(&'static str, Child)>,
    /// Other children (the single reference run).
    others: Vec<Child>,
}

impl Cluster {
    fn slurm(&self, program: &str) -> Command {
        let mut c = Command::new(program);
        c.env("SLURM_CONF", &self.conf);
        c
    }

    fn spawn_daemon(&mut self, name: &'static str, cmd: &mut Command) {
        let log = fs::File::create(self.dir.join(format!("{name}.out"))).unwrap();
        let child = cmd
            .stdin(Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .unwrap_or_else(|e| panic!("starting {name}: {e}"));
        self.daemons.push((name, child));
    }

    /// Panics (with its output) if a daemon has exited.
    fn check_daemons(&mut self) {
        for (name, child) in &mut self.daemons {
            if let Ok(Some(status)) = child.try_wait() {
                let log =
                    fs::read_to_string(self.dir.join(format!("{name}.out"))).unwrap_or_default();
                panic!("{name} exited ({status}):\n{log}");
            }
        }
    }

    /// `scontrol show job` fields of one job (`JobState`, `ExitCode`, `Restarts`, `Reason`).
    fn job(&self, id: &str) -> String {
        let out = output(self.slurm("scontrol").args(["show", "job", "-o", id]));
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    fn field(&self, id: &str, key: &str) -> String {
        let job = self.job(id);
        job.split_whitespace()
            .find_map(|kv| kv.strip_prefix(&format!("{key}=")))
            .unwrap_or("")
            .to_string()
    }

    fn queue_empty(&self) -> bool {
        let out = output(self.slurm("squeue").args(["-h", "-o", "%i"]));
        out.status.success() && out.stdout.is_empty()
    }

    /// Submits the array script from `work` with the PATH that finds bgn.
    fn sbatch(&self, work: &Path, args: &[&str], env: &[(&str, &str)]) -> String {
        let path = format!(
            "{}:{}",
            bgn().parent().unwrap().display(),
            std::env::var("PATH").unwrap_or_default()
        );
        let mut c = self.slurm("sbatch");
        c.current_dir(work).env("PATH", path).arg("--parsable");
        for (k, v) in env {
            c.env(k, v);
        }
        let id = run(c.args(args));
        id.trim().split(';').next().unwrap().to_string()
    }

    /// `scancel` with retries: a task that has just started may answer "Job can not be
    /// altered now, try again later" (exit status 229). It is not retried once `delivered`
    /// says the signal arrived anyway (a second one would make bgn quit at once).
    fn scancel(&self, args: &[&str], delivered: impl Fn() -> bool) {
        let start = Instant::now();
        loop {
            let out = output(self.slurm("scancel").args(args));
            if out.status.success() {
                return;
            }
            eprintln!(
                "scancel {args:?}: {} {}",
                out.status,
                String::from_utf8_lossy(&out.stderr).trim()
            );
            sleep(Duration::from_millis(300));
            if delivered() {
                return;
            }
            let id = args.last().unwrap();
            let state = self.field(id, "JobState");
            assert!(
                state == "RUNNING",
                "{id} is {state}: it ended before scancel {args:?} reached it \
                 (make the sweep longer)"
            );
            assert!(
                start.elapsed() < Duration::from_secs(20),
                "scancel {args:?} failed ({}): {}",
                out.status,
                String::from_utf8_lossy(&out.stderr)
            );
            sleep(Duration::from_millis(200));
        }
    }

    /// Requeues a task and lets it start at once (Slurm delays a requeued job by about two
    /// minutes: its BeginTime).
    /// Lets a task submitted with `--hold` be scheduled.
    fn release(&self, task: &str) {
        run(self.slurm("scontrol").args(["release", task]));
    }

    fn requeue(&self, task: &str) {
        run(self.slurm("scontrol").args(["requeue", task]));
        wait_for(
            &format!("{task} pending after the requeue"),
            Duration::from_secs(30),
            || self.field(task, "JobState") == "PENDING",
        );
        run(self
            .slurm("scontrol")
            .args(["update", &format!("JobId={task}"), "StartTime=now"]));
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let t = Instant::now();
        if self.conf.exists() && !self.daemons.is_empty() {
            let _ = self.slurm("scancel").args(["--user=root"]).output();
            let start = Instant::now();
            while start.elapsed() < Duration::from_secs(10) && !self.queue_empty() {
                sleep(Duration::from_millis(100));
            }
        }
        for child in &mut self.others {
            let _ = child.kill();
            let _ = child.wait();
        }
        // slurmd first (its job steps end with it), then slurmctld, then munged.
        for (name, child) in self.daemons.iter_mut().rev() {
            let _ = Command::new("kill")
                .args(["-TERM", &child.id().to_string()])
                .status();
            let start = Instant::now();
            loop {
                match child.try_wait() {
                    Ok(Some(_)) => break,
                    _ if start.elapsed() > Duration::from_secs(5) => {
                        eprintln!("{name} did not stop on SIGTERM: killing it");
                        let _ = child.kill();
                        let _ = child.wait();
                        break;
                    }
                    _ => sleep(Duration::from_millis(50)),
                }
            }
        }
        if !self.installed.is_empty() {
            let mut args = vec!["purge", "-y", "-q"];
            args.extend(self.installed.iter().map(String::as_str));
            let out = apt_get(&args);
            if !out.status.success() {
                eprintln!(
                    "apt-get purge failed:\n{}{}",
                    String::from_utf8_lossy(&out.stdout),
                    String::from_utf8_lossy(&out.stderr)
                );
            }
        }
        let _ = fs::remove_dir_all(&self.dir);
        eprintln!("cleanup: {:.1} s", t.elapsed().as_secs_f64());
    }
}

/// Installs the packages (what was missing) and starts the cluster; `None` means skipped.
fn start_cluster(dir: PathBuf) -> Option<Cluster> {
    let uid = Command::new("id").arg("-u").output().ok();
    if uid.is_none_or(|o| String::from_utf8_lossy(&o.stdout).trim() != "0") {
        skip("not root (installing Slurm needs root)");
        return None;
    }
    if Command::new("apt-get").arg("--version").output().is_err() {
        skip("no apt-get (the test installs Debian's Slurm packages)");
        return None;
    }
    let before = installed_packages();
    let mut cluster = Cluster {
        conf: dir.join("slurm.conf"),
        dir,
        installed: Vec::new(),
        daemons: Vec::new(),
        others: Vec::new(),
    };
    fs::create_dir_all(&cluster.dir).unwrap();

    let t = Instant::now();
    if PACKAGES.iter().any(|p| !before.contains(*p)) {
        let mut args = vec!["install", "-y", "-q", "--no-install-recommends"];
        args.extend(PACKAGES);
        let mut out = apt_get(&args);
        if !out.status.success() {
            // Stale or missing package lists: update them once and try again.
            let _ = apt_get(&["update", "-q"]);
            out = apt_get(&args);
        }
        // Whatever got installed is purged on drop, also after a failed install.
        let after = installed_packages();
        cluster.installed = after.difference(&before).cloned().collect();
        if !out.status.success() {
            skip(&format!(
                "apt-get install {} failed:\n{}{}",
                PACKAGES.join(" "),
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            ));
            return None;
        }
    }
    eprintln!(
        "installed {} packages in {:.1} s",
        cluster.installed.len(),
        t.elapsed().as_secs_f64()
    );

    // munged with its own key and socket, as root (-f: it would rather not).
    let d = cluster.dir.clone();
    let key_dir = d.join("munge-key");
    let sock_dir = d.join("munge");
    let state = d.join("ctld-state");
    let spool = d.join("slurmd-spool");
    for p in [&key_dir, &sock_dir, &state, &spool] {
        fs::create_dir_all(p).unwrap();
    }
    run(Command::new("chmod").arg("0700").arg(&key_dir));
    let key = key_dir.join("munge.key");
    let mut bytes = vec![0u8; 128];
    fs::File::open("/dev/urandom")
        .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut bytes))
        .unwrap();
    fs::File::create(&key).unwrap().write_all(&bytes).unwrap();
    run(Command::new("chmod").arg("0600").arg(&key));
    let socket = sock_dir.join("munge.socket");
    cluster.spawn_daemon(
        "munged",
        Command::new("munged")
            .args(["-F", "-f"])
            .arg(format!("--key-file={}", key.display()))
            .arg(format!("--socket={}", socket.display()))
            .arg(format!(
                "--pid-file={}",
                sock_dir.join("munged.pid").display()
            ))
            .arg(format!("--log-file={}", d.join("munged.log").display()))
            .arg(format!(
                "--seed-file={}",
                sock_dir.join("munged.seed").display()
            )),
    );
    wait_for("the munge socket", Duration::from_secs(10), || {
        socket.exists()
    });

    // One node, sized by slurmd -C; ports of its own, so that another Slurm on this
    // machine is left alone.
    let node = run(Command::new("slurmd").arg("-C"));
    let node = node.lines().next().unwrap().to_string();
    let name = node
        .split_whitespace()
        .find_map(|kv| kv.strip_prefix("NodeName="))
        .expect("slurmd -C names the node")
        .to_string();
    let cpus: usize = node
        .split_whitespace()
        .find_map(|kv| kv.strip_prefix("CPUs="))
        .and_then(|c| c.parse().ok())
        .expect("slurmd -C gives CPUs");
    let port = 20000 + (std::process::id() % 20000) as u16;
    let conf = format!(
        "ClusterName=bgntest
SlurmctldHost={name}(127.0.0.1)
SlurmctldPort={port}
SlurmdPort={}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket={socket}
CredType=cred/munge
StateSaveLocation={state}
SlurmdSpoolDir={spool}
SlurmctldPidFile={d}/slurmctld.pid
SlurmdPidFile={d}/slurmd.pid
SlurmctldLogFile={d}/slurmctld.log
SlurmdLogFile={d}/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
ReturnToService=2
{node} NodeAddr=127.0.0.1 State=UNKNOWN
PartitionName=debug Nodes={name} Default=YES MaxTime=INFINITE State=UP
",
        port + 1,
        socket = socket.display(),
        state = state.display(),
        spool = spool.display(),
        d = d.display(),
    );
    fs::write(&cluster.conf, conf).unwrap();
    let conf_path = cluster.conf.clone();
    cluster.spawn_daemon(
        "slurmctld",
        Command::new("slurmctld")
            .args(["-D", "-i", "-f"])
            .arg(&conf_path),
    );
    cluster.spawn_daemon(
        "slurmd",
        Command::new("slurmd").args(["-D", "-f"]).arg(&conf_path),
    );
    let t = Instant::now();
    wait_for(
        "sinfo to show the node idle",
        Duration::from_secs(30),
        || {
            cluster.check_daemons();
            let out = output(cluster.slurm("sinfo").args(["-h", "-o", "%t"]));
            String::from_utf8_lossy(&out.stdout).trim() == "idle"
        },
    );
    eprintln!(
        "cluster up ({name}, {cpus} CPUs) in {:.1} s",
        t.elapsed().as_secs_f64()
    );
    Some(cluster)
}

fn read(path: &Path) -> String {
    fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()))
}

fn complete(dir: &Path) -> bool {
    fs::read_to_string(dir.join("manifest.json")).is_ok_and(|m| m.contains("\"complete\": true"))
}

fn interrupted(dir: &Path) -> bool {
    fs::read_to_string(dir.join("manifest.json")).is_ok_and(|m| m.contains("\"complete\": false"))
}

fn assert_same_csvs(merged: &Path, single: &Path) {
    for csv in CSVS {
        let (a, b) = (merged.join(csv), single.join(csv));
        let (a, b) = (
            fs::read(&a).unwrap_or_else(|e| panic!("{}: {e}", a.display())),
            fs::read(&b).unwrap_or_else(|e| panic!("{}: {e}", b.display())),
        );
        assert!(
            a == b,
            "{csv} of the merged Slurm run differs from a single run ({} vs {} bytes)",
            a.len(),
            b.len()
        );
    }
}

fn logs(work: &Path, job: &str) -> Vec<(usize, String)> {
    (1..=4)
        .map(|k| (k, read(&work.join(format!("bgn-{job}_{k}.log")))))
        .collect()
}

/// How many merges the logs of an array report.
fn merges(logs: &[(usize, String)]) -> usize {
    logs.iter()
        .map(|(_, l)| l.matches("bgn-array: merging ").count())
        .sum()
}

#[test]
fn slurm_array_merges_by_itself_and_survives_stops_and_requeues() {
    let started = Instant::now();
    let dir = std::env::temp_dir().join(format!("bgn-slurm-test-{}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    let Some(mut cluster) = start_cluster(dir.clone()) else {
        return;
    };
    let work = dir.join("work");
    fs::create_dir_all(&work).unwrap();
    fs::write(work.join("sweep.toml"), SWEEP).unwrap();

    // The reference: one single-machine run of the whole sweep, beside the arrays.
    let single = work.join("single");
    let reference = Command::new(bgn())
        .current_dir(&work)
        .args(["run", "sweep.toml", "--quiet", "--out"])
        .arg(&single)
        .env("RAYON_NUM_THREADS", "1")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    cluster.others.push(reference);

    // 1. A plain array, with --cpus-per-task on the command line and extra bgn run args.
    let t = Instant::now();
    let script = script();
    let script = script.to_str().unwrap();
    let args = [
        "--array=1-4",
        "--cpus-per-task=1",
        script,
        "sweep.toml",
        "--backend",
        "cpu",
        "--quiet",
    ];
    let job = cluster.sbatch(&work, &args, &[]);
    wait_for("the first array", Duration::from_secs(60), || {
        cluster.check_daemons();
        cluster.queue_empty()
    });
    let runs: Vec<PathBuf> = fs::read_dir(work.join("bgn-runs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(runs.len(), 1, "one run directory under bgn-runs: {runs:?}");
    let run_dir = &runs[0];
    let run_name = run_dir.file_name().unwrap().to_str().unwrap().to_string();
    assert!(
        run_name.starts_with("sweep-") && run_name.len() == "sweep-".len() + 12,
        "the run directory is named by the sweep and a hash: {run_name}"
    );
    let logs1 = logs(&work, &job);
    for (k, log) in &logs1 {
        let shard = run_dir.join(format!("shard-{k}-of-4"));
        assert!(complete(&shard), "shard {k} is complete; log:\n{log}");
        assert!(
            read(&shard.join("manifest.json")).contains(", 1 threads)"),
            "--cpus-per-task=1 gives bgn 1 thread (shard {k})"
        );
        assert!(
            !log.contains("progress:"),
            "--quiet reached bgn run (task {k}):\n{log}"
        );
        assert_eq!(cluster.field(&format!("{job}_{k}"), "ExitCode"), "0:0");
    }
    assert_eq!(merges(&logs1), 1, "one merge in the first array's logs");
    let merged = run_dir.join("merged");
    assert!(complete(&merged), "the first array merged its shards");
    let ref_child = cluster.others.last_mut().unwrap();
    let status = ref_child.wait().unwrap();
    assert!(status.success(), "the single reference run: {status}");
    assert_same_csvs(&merged, &single);
    eprintln!(
        "array 1: merged, identical to a single run, {:.1} s",
        t.elapsed().as_secs_f64()
    );

    // The same submission again: every shard is complete, nothing is run or merged again.
    let t = Instant::now();
    let merged_manifest = read(&merged.join("manifest.json"));
    let again = cluster.sbatch(&work, &args, &[]);
    wait_for("the resubmitted array", Duration::from_secs(30), || {
        cluster.queue_empty()
    });
    for (k, log) in logs(&work, &again) {
        assert!(
            log.contains(&format!("shard {k}/4 is already complete")) && !log.contains("bgn run:"),
            "a resubmitted task skips its complete shard:\n{log}"
        );
    }
    assert_eq!(merges(&logs(&work, &again)), 0, "no second merge");
    assert_eq!(read(&merged.join("manifest.json")), merged_manifest);
    eprintln!(
        "resubmission: nothing rerun, {:.1} s",
        t.elapsed().as_secs_f64()
    );

    // 2. Stops and requeues, into a run directory named by BGN_RUN_DIR.
    let t = Instant::now();
    // Submitted held: task 3 is released only once 1 and 2 have been stopped, so that it
    // has just started when it is requeued (released with the others, it could start as
    // soon as 1 or 2 stopped and finish before the test got to it, a shard being a few
    // seconds of work).
    let args2 = ["--array=1-4", "--hold", script, "sweep.toml"];
    let job = cluster.sbatch(&work, &args2, &[("BGN_RUN_DIR", "stopped")]);
    for k in [1, 2, 4] {
        cluster.release(&format!("{job}_{k}"));
    }
    let run2 = work.join("stopped");
    let log_of =
        |k: usize| fs::read_to_string(work.join(format!("bgn-{job}_{k}.log"))).unwrap_or_default();
    let shard = |k: usize| run2.join(format!("shard-{k}-of-4"));
    let running = |k: usize| log_of(k).contains("progress:");

    // Task 1: SIGINT to the batch shell (as --signal=B:INT@120 sends it), passed on to bgn.
    // Task 2: SIGTERM to every process of the job (bgn gets it from Slurm, the shell passes
    // it on as SIGINT). Both at once: scancel can take a while (it retries a task that has
    // just started), and a task lasts a few seconds.
    let (t1, t2) = (format!("{job}_1"), format!("{job}_2"));
    wait_for("tasks 1 and 2 running", Duration::from_secs(30), || {
        running(1) && running(2)
    });
    std::thread::scope(|s| {
        s.spawn(|| {
            cluster.scancel(&["--batch", "--signal=INT", &t1], || {
                log_of(1).contains("interrupt: stopping")
            })
        });
        cluster.scancel(&["--full", "--signal=TERM", &t2], || {
            log_of(2).contains("SIGTERM")
        });
    });
    for (task, k, code) in [(&t1, 1, "130:0"), (&t2, 2, "143:0")] {
        wait_for(&format!("{task} to stop"), Duration::from_secs(30), || {
            cluster.field(task, "JobState") == "FAILED"
        });
        assert_eq!(
            cluster.field(task, "ExitCode"),
            code,
            "{task}:\n{}",
            log_of(k)
        );
        assert!(
            interrupted(&shard(k)),
            "shard {k} was stopped mid-run:\n{}",
            log_of(k)
        );
    }
    // Task 3 (released now, it starts on a CPU that 1 or 2 left): requeued while it runs
    // (Slurm sends SIGTERM to every process, bgn stops cleanly); then 1 and 2 are requeued.
    let t3 = format!("{job}_3");
    cluster.release(&t3);
    wait_for("task 3 running", Duration::from_secs(30), || running(3));
    cluster.requeue(&t3);
    assert!(
        interrupted(&shard(3)),
        "shard 3 was stopped mid-run:\n{}",
        log_of(3)
    );
    cluster.requeue(&t1);
    cluster.requeue(&t2);

    // The merged result appears by itself.
    let merged2 = run2.join("merged");
    // 20-30 s on a quiet 2-core machine; a loaded one (CI building beside it) took over 60.
    wait_for(
        "the merge after the requeues",
        Duration::from_secs(150),
        || {
            cluster.check_daemons();
            complete(&merged2) && cluster.queue_empty()
        },
    );
    let logs2 = logs(&work, &job);
    for (k, log) in &logs2 {
        let task = format!("{job}_{k}");
        assert_eq!(
            cluster.field(&task, "JobState"),
            "COMPLETED",
            "{task}:\n{log}"
        );
        if *k <= 3 {
            // Appended, not truncated: both runs of the task are in its log.
            assert_eq!(
                log.matches(&format!("bgn-array: task {k}/4")).count(),
                2,
                "task {k} ran twice and its log has both:\n{log}"
            );
            assert!(
                log.contains("continue with `bgn run --resume")
                    && log.contains("bgn-array: resuming"),
                "task {k} was interrupted, then resumed:\n{log}"
            );
            assert_eq!(cluster.field(&task, "Restarts"), "1");
        }
    }
    assert!(logs2[0].1.contains("interrupt: stopping"), "{}", logs2[0].1);
    for k in [1, 2] {
        assert!(
            logs2[k].1.contains("SIGTERM: stopping"),
            "task {} stopped on SIGTERM:\n{}",
            k + 1,
            logs2[k].1
        );
    }
    assert_eq!(merges(&logs2), 1, "exactly one merge:\n{logs2:#?}");
    assert_same_csvs(&merged2, &single);
    eprintln!(
        "array 2: stopped (SIGINT, SIGTERM, requeue), requeued, merged by itself, \
         identical, {:.1} s",
        t.elapsed().as_secs_f64()
    );

    drop(cluster);
    eprintln!(
        "tests/slurm.rs: wall time {:.1} s (install, cluster, 3 arrays, cleanup)",
        started.elapsed().as_secs_f64()
    );
}
