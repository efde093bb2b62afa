"""kill -9 at random moments (a manual check, not run by CI: minutes of machine time).

    python3 tests/python/kill9_chaos.py target/release/layup [SEED] [SECONDS]

Starts `layup serve` (2 workers) on a fresh SQLite file, then for SECONDS (default 240)
submits table-job and part-A jobs (idempotency keys, some re-submitted, some cancelled) and
kills the server with SIGKILL every 0.2-3 s, restarting it each time; then lets the queue
drain and prints one JSON report: jobs by status, how many distinct plans each kind ended with
(1: every re-run gave the same plan), the jobs that did not succeed and were not cancelled
(`bad`, expected empty), acknowledged cancels that did not end cancelled, and SQLite's
integrity check. Between kills it also judges droop readings of succeeded table jobs over REST
in executions (`chaos-e…`); at the end every execution's stored session must agree with its
decision history (its corrected stages are the stages with a `correct` decision, its count the
judged observations): a decision and the session state it made are stored together or not at
all — also with bursts of three observations at once in one execution, and with executions
and cancelled jobs deleted now and then (a deleted job must be gone, no row left naming it). Exit code 1 when `bad` or `executions_inconsistent` is not empty or the integrity check
fails.
"""
import atexit, json, os, random, signal, sqlite3, subprocess, sys, tempfile, threading, time, urllib.request, urllib.error
BIN = sys.argv[1]; SEED = int(sys.argv[2]) if len(sys.argv) > 2 else 1
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
random.seed(SEED)
work = tempfile.mkdtemp(prefix=f"layup-chaos{SEED}-")
db = f"sqlite://{work}/layup.db"
PORT = 18080 + SEED
def start():
    log = open(f"{work}/server.log", "a")
    return subprocess.Popen([BIN, "serve", "--http", f"127.0.0.1:{PORT}", "--grpc", f"127.0.0.1:{PORT+1000}",
                             "--db", db, "--workers", "2", "--mold-dir", os.path.join(REPO, "examples/parts")],
                            stdout=log, stderr=log)
def req(method, path, body=None, headers={}):
    data = json.dumps(body).encode() if body is not None else None
    r = urllib.request.Request(f"http://127.0.0.1:{PORT}{path}", data=data, method=method,
                               headers={"content-type": "application/json", **headers})
    try:
        with urllib.request.urlopen(r, timeout=10) as resp:
            return resp.status, json.loads(resp.read() or b"null")
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read() or b"null")
def wait_up(p):
    for _ in range(300):
        if p.poll() is not None: raise SystemExit(f"server exited {p.returncode}")
        try:
            if req("GET", "/readyz")[0] == 200: return
        except Exception: pass
        time.sleep(0.1)
    raise SystemExit("server not ready")
table = json.load(open(os.path.join(REPO, "examples/table_job.json")))
parta = json.load(open(os.path.join(REPO, "examples/parts/part_a.json")))
# Part A without the material-branch check (3x its planning time): what is checked here is the
# queue and the store under kill -9, and the drain stays within minutes; table jobs keep it on.
parta.setdefault("search", {})["material_branch"] = 0
parts = {"table": table, "part_a": parta}
submitted = {}   # key -> (id, kind)
try:
    req("GET", "/readyz")
    raise SystemExit(f"port {PORT} already answers (a server left from another run?): pick another SEED")
except (urllib.error.URLError, ConnectionError, TimeoutError):
    pass
p = start(); wait_up(p)
# Whatever ends this script (an assertion, a drain timeout) stops the server it started.
atexit.register(lambda: p.poll() is None and (p.send_signal(signal.SIGKILL), p.wait()))
kills = 0; n = 0; acked_cancel = set(); executions = {}   # execution id -> job id
deleted = set(); deleted_executions = 0
deadline = time.time() + (float(sys.argv[3]) if len(sys.argv) > 3 else 240.0)
while time.time() < deadline:
    # submit a few jobs, some re-submitted with the same key
    for _ in range(random.randint(0, 3)):
        kind = random.choice(["table", "table", "table", "part_a"])
        key = f"k{n}"; n += 1
        body = json.loads(json.dumps(parts[kind])); body["name"] = key
        try:
            st, js = req("POST", "/v1/jobs", body, {"Idempotency-Key": key})
        except Exception as e:
            continue
        if st in (200, 202):
            submitted[key] = (js["id"], kind)
        else:
            raise SystemExit(f"submit {st} {js}")
    # (A deleted job's key is free again: re-submitting it makes a new job, so those are skipped.)
    live = [k for k in submitted if k not in deleted]
    if live and random.random() < 0.3:
        key = random.choice(live); body = json.loads(json.dumps(parts[submitted[key][1]])); body["name"] = key
        try:
            st, js = req("POST", "/v1/jobs", body, {"Idempotency-Key": key})
            assert st in (200, 202) and js["id"] == submitted[key][0], (st, js, submitted[key])
        except (urllib.error.URLError, ConnectionError, TimeoutError): pass
    if submitted and random.random() < 0.1:
        key = random.choice(list(submitted))
        try:
            st, js = req("POST", f"/v1/jobs/{submitted[key][0]}/cancel")
            if st in (200, 202): acked_cancel.add(key)
        except Exception: pass
    # Monitoring in executions: a droop reading of a succeeded table job (some beyond the
    # tolerance, so corrected), in a few executions per job.
    done = [jid for jid, kind in submitted.values() if kind == "table"]
    for _ in range(random.randint(0, 3)):
        if not done: break
        jid = random.choice(done)
        try:
            st, js = req("GET", f"/v1/jobs/{jid}")
            if st != 200 or js["status"] != "succeeded": continue
            eid = f"chaos-e{random.randint(0, 5)}-{jid[:8]}"
            obs = {"stage": random.randint(0, 2), "execution_id": eid,
                   "measured": [{"name": "droop", "value": random.uniform(0.05, 0.13)}]}
            # Sometimes three at once in the execution (judged one after the other).
            burst = [threading.Thread(target=lambda: req("POST", f"/v1/jobs/{jid}/observations", obs))
                     for _ in range(2 if random.random() < 0.2 else 0)]
            for t in burst: t.start()
            st, js = req("POST", f"/v1/jobs/{jid}/observations", obs)
            for t in burst: t.join()
            if st == 200: executions[eid] = jid
        except Exception: pass
    # Deletions: an execution now and then, and a cancelled job.
    try:
        if executions and random.random() < 0.1:
            eid = random.choice(list(executions))
            st, _ = req("DELETE", f"/v1/jobs/{executions[eid]}/executions/{eid}")
            if st == 200: deleted_executions += 1
        gone = [k for k in acked_cancel if k not in deleted]
        if gone and random.random() < 0.1:
            key = random.choice(gone)
            st, _ = req("DELETE", f"/v1/jobs/{submitted[key][0]}")
            if st == 200: deleted.add(key)
    except Exception: pass
    time.sleep(random.uniform(0.2, 3.0))
    p.send_signal(signal.SIGKILL); p.wait(); kills += 1
    p = start(); wait_up(p)
# drain
t0 = time.time()
while True:
    st, js = req("GET", "/v1/jobs?limit=200")
    statuses = {}
    for key, (jid, kind) in submitted.items():
        s, j = req("GET", f"/v1/jobs/{jid}")
        if key in deleted:
            assert s == 404, (s, j, key, "deleted, yet there")
            continue
        assert s == 200, (s, j, key)
        statuses[key] = j
    pending = [k for k, j in statuses.items() if j["status"] in ("queued", "running")]
    if not pending: break
    if time.time() - t0 > 3600: raise SystemExit(f"not drained: {pending}")
    time.sleep(2)
plans = {}
bad = []
for key, j in statuses.items():
    kind = submitted[key][1]
    if j["status"] == "succeeded":
        s, plan = req("GET", f"/v1/jobs/{j['id']}/plan")
        assert s == 200, (s, plan)
        sig = json.dumps([[(g["position"], g["rotation_vector"]) for g in st_["grasps"]] for st_ in plan["stages"]], sort_keys=True)
        plans.setdefault(kind, set()).add((sig, plan["total_time_s"]))
    elif j["status"] == "cancelled":
        pass
    else:
        bad.append((key, j["status"], j.get("error"), j.get("attempts")))
# Every execution's stored session against its history (also those whose POST the kill cut off).
inconsistent = []
seen_exec = 0
for jid in set(executions.values()):
    st, ex = req("GET", f"/v1/jobs/{jid}/executions")
    if st == 404: continue
    for e in ex["executions"]:
        seen_exec += 1
        st, h = req("GET", f"/v1/jobs/{jid}/decisions?execution_id={e['execution_id']}")
        rows = [r for r in h["decisions"] if r["decision"] != "rejected"]
        corrected = sorted({r["stage"] for r in rows if r["decision"] == "correct"})
        if corrected != e["corrected_stages"] or len(rows) != e["observations"]:
            inconsistent.append((jid, e["execution_id"], corrected, e["corrected_stages"], len(rows), e["observations"]))
p.send_signal(signal.SIGKILL); p.wait()
con = sqlite3.connect(f"{work}/layup.db"); ic = con.execute("pragma integrity_check").fetchone()[0]
orphans = sum(con.execute(f"SELECT COUNT(*) FROM {t} WHERE job_id NOT IN (SELECT id FROM jobs)").fetchone()[0]
              for t in ("plans", "decisions", "executions"))
print(json.dumps({"seed": SEED, "kills": kills, "jobs": len(submitted), "deleted_jobs": len(deleted),
                  "deleted_executions": deleted_executions, "orphan_rows": orphans,
                  "by_status": {s: sum(1 for j in statuses.values() if j["status"] == s) for s in ("succeeded","failed","cancelled")},
                  "distinct_plans": {k: len(v) for k, v in plans.items()},
                  "T": {k: sorted(t for _, t in v) for k, v in plans.items()},
                  "bad": bad, "cancel_acked_not_cancelled": [k for k in acked_cancel if k not in deleted and statuses[k]["status"] not in ("cancelled",)],
                  "executions": seen_exec, "executions_inconsistent": inconsistent,
                  "integrity": ic, "work": work}, indent=1))
sys.exit(1 if bad or inconsistent or orphans or ic != "ok" else 0)
