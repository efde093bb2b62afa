//! Mutated and malformed requests against a running server, as an API fuzzer sends them: job
//! bodies with fields deleted, added or replaced by values of the wrong type or absurd size,
//! raw garbage, bad ids, stage indexes and query strings. Every answer must be a 2xx or a 4xx
//! with a JSON error naming what is wrong — never a 5xx — and the server must keep answering.

mod support;

use serde_json::{Value, json};
use support::*;

/// A small deterministic generator (the same requests every run).
struct Lcg(u64);

impl Lcg {
    fn pick(&mut self, n: usize) -> usize {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((self.0 >> 33) % n as u64) as usize
    }
}

fn junk(r: &mut Lcg) -> Value {
    let values = [
        Value::Null,
        json!(true),
        json!(-1),
        json!(0),
        json!(1e308),
        json!(-1e308),
        json!("NaN"),
        json!(""),
        json!("x".repeat(5000)),
        json!([]),
        json!({}),
        json!([1, 2, 3]),
        json!([[0, 0]]),
        json!({"a": 1}),
        json!(1.5),
        json!(u64::MAX),
        json!("1e999"),
        json!([[0, 0], [0, 0], [0, 0]]),
        json!([[1e300, 0], [1, 1], [0, 1]]),
    ];
    values[r.pick(values.len())].clone()
}

#[derive(Clone)]
enum Step {
    Key(String),
    Index(usize),
}

/// Every path into `v` (object keys, the first four items of arrays).
fn paths(v: &Value, at: &mut Vec<Step>, out: &mut Vec<Vec<Step>>) {
    if !at.is_empty() {
        out.push(at.clone());
    }
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                at.push(Step::Key(k.clone()));
                paths(x, at, out);
                at.pop();
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().take(4).enumerate() {
                at.push(Step::Index(i));
                paths(x, at, out);
                at.pop();
            }
        }
        _ => {}
    }
}

/// The value at `path` inside `v`.
fn walk<'a>(v: &'a mut Value, path: &[Step]) -> Option<&'a mut Value> {
    let mut at = v;
    for step in path {
        at = match step {
            Step::Key(k) => at.get_mut(k.as_str())?,
            Step::Index(i) => at.get_mut(*i)?,
        };
    }
    Some(at)
}

/// `job` with one to three of its fields deleted, joined by an unknown one, or replaced.
fn mutate(job: &Value, r: &mut Lcg) -> Value {
    let mut all = Vec::new();
    paths(job, &mut Vec::new(), &mut all);
    let mut out = job.clone();
    for _ in 0..1 + r.pick(3) {
        let path = &all[r.pick(all.len())];
        let Some(parent) = walk(&mut out, &path[..path.len() - 1]) else {
            continue;
        };
        let choice = r.pick(10);
        let value = junk(r);
        match (path.last().unwrap(), parent) {
            (Step::Key(k), Value::Object(m)) if choice < 3 => {
                m.remove(k);
            }
            (Step::Key(_), Value::Object(m)) if choice < 4 => {
                m.insert("unknown_field".into(), value);
            }
            (Step::Key(k), Value::Object(m)) => {
                m.insert(k.clone(), value);
            }
            (Step::Index(i), Value::Array(a)) if *i < a.len() => a[*i] = value,
            _ => {}
        }
    }
    out
}

fn assert_answered(what: &str, code: u16, body: &str) {
    assert!(code < 500, "{what}: {code} {body}");
    if code >= 400 {
        let v: Value = serde_json::from_str(body).unwrap_or_else(|e| {
            panic!("{what}: {code} with a body that is not JSON ({e}): {body}")
        });
        assert!(
            v["error"].as_str().is_some_and(|e| !e.is_empty()),
            "{what}: {code} without an error name: {body}"
        );
    }
}

async fn send(
    s: &Server,
    method: reqwest::Method,
    path: &str,
    body: Option<Vec<u8>>,
) -> (u16, String) {
    let mut req = client()
        .request(method, s.url(path))
        .header("content-type", "application/json");
    if let Some(b) = body {
        req = req.body(b);
    }
    let resp = req.send().await.expect("the server answers");
    let code = resp.status().as_u16();
    (code, resp.text().await.unwrap_or_default())
}

#[tokio::test(flavor = "multi_thread")]
async fn mutated_and_malformed_requests_get_4xx_never_5xx() {
    use reqwest::Method;
    let s = Server::start(1, &[]);
    let job = table_job();
    let mut r = Lcg(20261213);
    let mut accepted = 0;
    for i in 0..120 {
        let m = mutate(&job, &mut r);
        let body = serde_json::to_vec(&m).unwrap();
        let (code, text) = send(&s, Method::POST, "/v1/jobs", Some(body)).await;
        assert_answered(&format!("job {i}: {m}"), code, &text);
        if code < 300 {
            accepted += 1;
            let v: Value = serde_json::from_str(&text).unwrap();
            let id = v["id"].as_str().expect("an accepted job has an id");
            let (code, text) = send(&s, Method::POST, &format!("/v1/jobs/{id}/cancel"), None).await;
            assert_answered("cancel", code, &text);
        }
        if i % 6 == 0 {
            let raw: Vec<u8> = (0..r.pick(200)).map(|_| r.pick(256) as u8).collect();
            let (code, text) = send(&s, Method::POST, "/v1/jobs", Some(raw)).await;
            assert_answered("raw bytes", code, &text);
            let batch = json!({"jobs": [mutate(&job, &mut r), mutate(&job, &mut r)]});
            let (code, text) = send(
                &s,
                Method::POST,
                "/v1/batches",
                Some(serde_json::to_vec(&batch).unwrap()),
            )
            .await;
            assert_answered("batch", code, &text);
            let mold = json!({"name": junk(&mut r), "stl": junk(&mut r)});
            let (code, text) = send(
                &s,
                Method::POST,
                "/v1/molds",
                Some(serde_json::to_vec(&mold).unwrap()),
            )
            .await;
            assert_answered("mold", code, &text);
        }
    }
    // Some mutations are harmless (an unknown field, a changed number within range): those
    // jobs are accepted; most are not.
    assert!(accepted > 0 && accepted < 120, "{accepted} of 120 accepted");
    let ids = [
        "nope",
        "00000000-0000-0000-0000-000000000000",
        "%00",
        "..%2F..%2Fetc",
    ];
    let stages = ["0", "-1", "99999999999999999999", "abc", "1e3"];
    for id in ids {
        for st in stages {
            for path in [
                format!("/v1/jobs/{id}/stages/{st}"),
                format!("/v1/jobs/{id}/stages/{st}/sheet.obj"),
            ] {
                let (code, text) = send(&s, Method::GET, &path, None).await;
                assert_answered(&path, code, &text);
            }
            let path = format!("/v1/jobs/{id}/stages/{st}/cloud");
            let (code, text) =
                send(&s, Method::POST, &path, Some(b"\x00\x01garbage".to_vec())).await;
            assert_answered(&path, code, &text);
        }
        for path in [
            format!("/v1/jobs/{id}"),
            format!("/v1/jobs/{id}/plan"),
            format!("/v1/jobs/{id}/decisions"),
            format!("/v1/batches/{id}"),
            format!("/v1/molds/{id}"),
            format!("/v1/molds/{id}/mesh.obj"),
            format!("/v1/jobs/{id}/mold.obj"),
            format!("/v1/molds/{id}/mesh.obj?max_triangles=-1"),
            format!("/v1/jobs/{id}/mold.obj?max_triangles=1e99"),
            format!("/v1/jobs/{id}/mold.obj?max_triangles=3&x=1"),
        ] {
            let (code, text) = send(&s, Method::GET, &path, None).await;
            assert_answered(&path, code, &text);
        }
        let obs = json!({"stage": junk(&mut r), "forces": junk(&mut r)});
        let path = format!("/v1/jobs/{id}/observations");
        let (code, text) = send(&s, Method::POST, &path, Some(obs.to_string().into_bytes())).await;
        assert_answered(&path, code, &text);
    }
    for q in [
        "?limit=-1",
        "?limit=99999999999999999999",
        "?status=foo",
        "?cursor=%ff%fe",
        "?limit=abc",
        "?offset=-5",
    ] {
        let path = format!("/v1/jobs{q}");
        let (code, text) = send(&s, Method::GET, &path, None).await;
        assert_answered(&path, code, &text);
    }
    // Still up, and the accepted jobs are all there.
    let (code, _) = send(&s, Method::GET, "/healthz", None).await;
    assert_eq!(code, 200);
    let (code, v) = get_json(&s, "/v1/jobs?limit=500").await;
    assert_eq!(code, 200);
    let listed = v
        .as_array()
        .or_else(|| v["jobs"].as_array())
        .map_or(0, Vec::len);
    assert!(
        listed >= accepted,
        "{listed} jobs listed, {accepted} accepted"
    );
}
