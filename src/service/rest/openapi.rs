//! The OpenAPI document (`GET /openapi.json`, utoipa) with the JOB JSON Schema of
//! `schemas/job.schema.json` as `components.schemas.Job`, and the vendored Swagger UI at `/docs`.

use utoipa::OpenApi;
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};

use super::{batches, jobs, molds, observations, system};

struct Bearer;

impl utoipa::Modify for Bearer {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        let c = openapi.components.get_or_insert_with(Default::default);
        c.add_security_scheme(
            "bearer",
            SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build()),
        );
    }
}

#[derive(OpenApi)]
#[openapi(
    info(title = "layup-planner", description = "Grasp planning for robotic composite sheet layup. SI units throughout."),
    paths(
        jobs::submit, jobs::list, jobs::get_job, jobs::delete_job, jobs::cancel, jobs::keep, jobs::unkeep, jobs::plan, jobs::stage,
        jobs::stage_obj, jobs::mold_obj, batches::submit, batches::list, batches::get_batch, batches::cancel, batches::delete, molds::upload, molds::list,
        molds::get_mold, molds::mesh_obj, molds::delete_mold, observations::observe, observations::cloud_file,
        observations::decisions, observations::executions, observations::execution, observations::delete_execution,
        system::healthz, system::readyz, system::metrics,
    ),
    modifiers(&Bearer),
    tags(
        (name = "jobs", description = "Planning jobs: submit, watch, cancel, fetch plans"),
        (name = "batches", description = "Many jobs under one id (overnight planning)"),
        (name = "molds", description = "Mold meshes uploaded once, referenced by id"),
        (name = "monitoring", description = "Observations of the executing cell judged against the plan"),
        (name = "system", description = "Health, readiness, metrics"),
    )
)]
pub struct ApiDoc;

const JOB_SCHEMA: &str = include_str!("../../../schemas/job.schema.json");

/// The OpenAPI document as JSON, with the JOB schema spliced in. Without `auth` (no tokens
/// configured: the server answers every request unauthenticated, on loopback) it declares no
/// security, so that a client generated from it sends no token and a checker expects none.
/// Without `mold_files` (no `mold_dir` configured) a JOB's mold is an uploaded id or inline
/// only: the `file` form, which such a server refuses, is left out.
pub fn document(auth: bool, mold_files: bool) -> serde_json::Value {
    let mut doc = serde_json::to_value(ApiDoc::openapi()).expect("openapi serialises");
    if !auth {
        if let Some(paths) = doc["paths"].as_object_mut() {
            for op in paths.values_mut().filter_map(|p| p.as_object_mut()) {
                for o in op.values_mut().filter_map(|o| o.as_object_mut()) {
                    o.remove("security");
                }
            }
        }
        if let Some(c) = doc["components"].as_object_mut() {
            c.remove("securitySchemes");
        }
    }
    // Every operation may meet the HTTP layer's request-line limit (hyper answers 414 with an
    // empty body before any handler runs, e.g. a path parameter holding a whole document).
    if let Some(paths) = doc["paths"].as_object_mut() {
        for op in paths.values_mut().filter_map(|p| p.as_object_mut()) {
            for o in op.values_mut().filter_map(|o| o.as_object_mut()) {
                if let Some(r) = o.get_mut("responses").and_then(|r| r.as_object_mut()) {
                    r.entry("414").or_insert_with(|| {
                        serde_json::json!({
                            "description": "URI too long: the request line is over the HTTP \
                                            layer's limit (no body)"
                        })
                    });
                }
            }
        }
    }
    // The JOB schema's internal references point at its own `$defs`; re-root them.
    let text = JOB_SCHEMA.replace("\"#/$defs/", "\"#/components/schemas/Job/$defs/");
    let mut schema: serde_json::Value = serde_json::from_str(&text).expect("job schema is JSON");
    if let Some(o) = schema.as_object_mut() {
        o.remove("$schema");
        o.remove("$id");
    }
    if !mold_files
        && let Some(forms) = schema
            .pointer_mut("/properties/mold/oneOf")
            .and_then(|f| f.as_array_mut())
    {
        forms.retain(|f| f.pointer("/properties/file").is_none());
    }
    doc["components"]["schemas"]["Job"] = schema;
    // The submit body is a JOB.
    if let Some(c) =
        doc.pointer_mut("/paths/~1v1~1jobs/post/requestBody/content/application~1json/schema")
    {
        *c = serde_json::json!({"$ref": "#/components/schemas/Job"});
    }
    // So are a batch's jobs.
    if let Some(c) = doc.pointer_mut("/components/schemas/BatchRequest/properties/jobs/items") {
        *c = serde_json::json!({"$ref": "#/components/schemas/Job"});
    }
    binary_bodies(&mut doc);
    add_examples(&mut doc);
    add_links(&mut doc);
    // An observation must hold something to judge (the server refuses one that does not).
    if let Some(o) = doc
        .pointer_mut("/components/schemas/ObservationBody")
        .and_then(|o| o.as_object_mut())
    {
        let any: Vec<serde_json::Value> = OBSERVATION_CONTENT
            .iter()
            .map(|f| serde_json::json!({"required": [f], "properties": {*f: {"minItems": 1}}}))
            .collect();
        o.insert("anyOf".into(), serde_json::Value::Array(any));
    }
    doc
}

/// A file sent as the request body (a mold, a cloud) is bytes: a binary string, not the array of
/// integers its `Vec<u8>` would read as (clients and checkers would send JSON `[…]`).
fn binary_bodies(doc: &mut serde_json::Value) {
    let Some(paths) = doc["paths"].as_object_mut() else {
        return;
    };
    for op in paths
        .values_mut()
        .filter_map(|i| i.as_object_mut())
        .flat_map(|i| i.values_mut())
    {
        if let Some(c) = op.pointer_mut("/requestBody/content/application~1octet-stream") {
            c["schema"] = serde_json::json!({"type": "string", "format": "binary"});
        }
    }
}

/// What an observation judges: at least one of these lists is not empty.
const OBSERVATION_CONTENT: [&str; 3] = ["clouds", "measured", "wrenches"];

/// The example table job (`examples/table_job.json`: an inline 1.2 m × 0.9 m table mold, three
/// zones, two UR10s), a job every server accepts and plans in seconds.
const TABLE_JOB: &str = include_str!("../../../examples/table_job.json");

/// Request examples that work as they stand (Swagger UI's "Try it out" starts from them; API
/// checkers submit them and follow the links to the created job).
fn add_examples(doc: &mut serde_json::Value) {
    let job: serde_json::Value = serde_json::from_str(TABLE_JOB).expect("table job is JSON");
    let examples = [
        ("/v1/jobs", job.clone()),
        (
            "/v1/batches",
            serde_json::json!({"name": "table family", "jobs": [job]}),
        ),
        (
            "/v1/jobs/{id}/observations",
            serde_json::json!({
                "stage": 1,
                "execution_id": "ply-1",
                "measured": [{"name": "droop", "value": 0.08}],
            }),
        ),
    ];
    for (path, example) in examples {
        let pointer = format!(
            "/paths/{}/post/requestBody/content/application~1json",
            path.replace('/', "~1")
        );
        if let Some(m) = doc.pointer_mut(&pointer).and_then(|m| m.as_object_mut()) {
            m.insert("example".into(), example);
        }
    }
    // A mold upload that works as it stands: an ASCII STL (the `format` parameter's example).
    if let Some(m) = doc
        .pointer_mut("/paths/~1v1~1molds/post/requestBody/content/application~1octet-stream")
        .and_then(|m| m.as_object_mut())
    {
        m.insert("example".into(), EXAMPLE_STL.into());
    }
}

/// A 1 m × 1 m flat square at z = 0 in metres, two facets: the mold upload's example.
const EXAMPLE_STL: &str = "solid square\n\
facet normal 0 0 1\n outer loop\n  vertex 0 0 0\n  vertex 1 0 0\n  vertex 1 1 0\n endloop\nendfacet\n\
facet normal 0 0 1\n outer loop\n  vertex 0 0 0\n  vertex 1 1 0\n  vertex 0 1 0\n endloop\nendfacet\n\
endsolid square\n";

/// What a created resource's id (`$response.body#/id`) leads to: per creating operation (path,
/// method, its success statuses) the operations that take that id as their `id` path parameter.
/// Clients and stateful API checkers follow these from a submit to the job's status, plan and
/// monitoring, or from an upload to the mold.
const LINKS: &[(&str, &str, &[&str], &[&str])] = &[
    (
        "/v1/jobs",
        "post",
        &["200", "202"],
        &[
            "get_job",
            "cancel_job",
            "delete_job",
            "keep_job",
            "unkeep_job",
            "get_plan",
            "get_stage",
            "get_stage_sheet_obj",
            "get_job_mold_obj",
            "observe",
            "observe_cloud_file",
            "list_decisions",
            "list_executions",
        ],
    ),
    (
        "/v1/batches",
        "post",
        &["200", "202"],
        &["get_batch", "cancel_batch", "delete_batch"],
    ),
    (
        "/v1/molds",
        "post",
        &["200", "201"],
        &["get_mold", "get_mold_mesh_obj", "delete_mold"],
    ),
];

/// What an observation's decision leads to: the execution it was judged in (its job's id from
/// the request's path, the execution's from the decision).
const EXECUTION_LINKS: (&str, &str, &[&str], &[&str]) = (
    "/v1/jobs/{id}/observations",
    "post",
    &["200"],
    &["get_execution", "delete_execution"],
);

fn add_links(doc: &mut serde_json::Value) {
    let by_id = serde_json::json!({"id": "$response.body#/id"});
    let execution = serde_json::json!({
        "id": "$request.path.id",
        "execution_id": "$response.body#/execution_id",
    });
    let all = LINKS
        .iter()
        .map(|l| (l, &by_id))
        .chain([(&EXECUTION_LINKS, &execution)]);
    for (&(path, method, statuses, targets), parameters) in all {
        for status in statuses {
            let pointer = format!(
                "/paths/{}/{method}/responses/{status}",
                path.replace('/', "~1")
            );
            let Some(r) = doc.pointer_mut(&pointer).and_then(|r| r.as_object_mut()) else {
                continue;
            };
            let links: serde_json::Map<String, serde_json::Value> = targets
                .iter()
                .map(|&op| {
                    (
                        op.to_string(),
                        serde_json::json!({"operationId": op, "parameters": parameters}),
                    )
                })
                .collect();
            r.insert("links".into(), serde_json::Value::Object(links));
        }
    }
}

/// `GET /openapi.json` and the Swagger UI at `/docs`, its assets compiled into the binary (no download at build time).
pub fn swagger<S: Clone + Send + Sync + 'static>(auth: bool, mold_files: bool) -> axum::Router<S> {
    let ui: axum::Router = utoipa_swagger_ui::SwaggerUi::new("/docs")
        .external_url_unchecked("/openapi.json", document(auth, mold_files))
        .into();
    ui.with_state(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The served JOB schema offers the `file` form of the mold only where the server reads
    /// mold files (a `mold_dir`), and declares security only with tokens.
    #[test]
    fn the_document_follows_the_servers_configuration() {
        let forms = |d: &serde_json::Value| {
            d.pointer("/components/schemas/Job/properties/mold/oneOf")
                .and_then(|f| f.as_array())
                .map(|f| f.len())
        };
        assert_eq!(forms(&document(false, true)), Some(3));
        assert_eq!(forms(&document(true, false)), Some(2));
        assert!(document(true, false)["components"]["securitySchemes"].is_object());
        assert!(document(false, true)["components"]["securitySchemes"].is_null());
    }

    /// Operation ids are unique (OpenAPI requires it; client generators name methods by them),
    /// and every link names an operation that exists and takes an `id` path parameter.
    #[test]
    fn operation_ids_are_unique_and_every_link_leads_to_an_operation_taking_the_id() {
        let doc = document(false, true);
        let mut ops = std::collections::BTreeMap::new();
        for (path, item) in doc["paths"].as_object().unwrap() {
            for (method, op) in item.as_object().unwrap() {
                let id = op["operationId"].as_str().unwrap().to_string();
                let takes_id = op["parameters"]
                    .as_array()
                    .is_some_and(|ps| ps.iter().any(|p| p["name"] == "id" && p["in"] == "path"));
                let before = ops.insert(id.clone(), takes_id);
                assert!(
                    before.is_none(),
                    "operationId `{id}` twice ({method} {path})"
                );
            }
        }
        assert_eq!(ops.len(), 30);
        let mut links = 0;
        for &(path, method, statuses, targets) in LINKS {
            for status in statuses {
                let pointer = format!(
                    "/paths/{}/{method}/responses/{status}/links",
                    path.replace('/', "~1")
                );
                let l = doc.pointer(&pointer).unwrap_or_else(|| panic!("{pointer}"));
                assert_eq!(l.as_object().unwrap().len(), targets.len());
                for t in targets {
                    assert_eq!(ops.get(*t), Some(&true), "link to `{t}`");
                    links += 1;
                }
            }
        }
        assert_eq!(links, 2 * 13 + 2 * 3 + 2 * 3);
        // An observation's decision leads to its execution: both path parameters named.
        let (path, _, _, targets) = EXECUTION_LINKS;
        let l = &doc["paths"][path]["post"]["responses"]["200"]["links"];
        assert_eq!(l.as_object().map(|l| l.len()), Some(targets.len()));
        for t in targets {
            let (_, op) = doc["paths"]
                .as_object()
                .unwrap()
                .iter()
                .flat_map(|(p, item)| item.as_object().unwrap().values().map(move |op| (p, op)))
                .find(|(_, op)| op["operationId"] == *t)
                .unwrap_or_else(|| panic!("no operation `{t}`"));
            let params: Vec<&str> = op["parameters"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|p| p["in"] == "path")
                .map(|p| p["name"].as_str().unwrap())
                .collect();
            assert_eq!(params, ["id", "execution_id"], "`{t}`");
            assert_eq!(
                l[t]["parameters"]["execution_id"],
                "$response.body#/execution_id"
            );
        }
    }

    /// Files sent as bodies (the mold upload, a cloud file) are declared as binary strings, and
    /// the mold upload's example is one.
    #[test]
    fn file_bodies_are_binary_strings() {
        let doc = document(false, true);
        let mut bodies = 0;
        for item in doc["paths"].as_object().unwrap().values() {
            for op in item.as_object().unwrap().values() {
                if let Some(c) = op.pointer("/requestBody/content/application~1octet-stream") {
                    assert_eq!(
                        c["schema"],
                        serde_json::json!({"type": "string", "format": "binary"})
                    );
                    bodies += 1;
                }
            }
        }
        assert_eq!(bodies, 2);
        let upload = &doc["paths"]["/v1/molds"]["post"]["requestBody"]["content"];
        assert!(
            upload["application/octet-stream"]["example"]
                .as_str()
                .is_some_and(|s| s.starts_with("solid "))
        );
    }

    /// The observation schema asks for something to judge, naming its own array properties.
    #[test]
    fn an_observation_must_hold_clouds_measured_values_or_wrenches() {
        let doc = document(false, true);
        let o = &doc["components"]["schemas"]["ObservationBody"];
        let any = o["anyOf"].as_array().unwrap();
        assert_eq!(any.len(), 3);
        for (alt, name) in any.iter().zip(OBSERVATION_CONTENT) {
            assert_eq!(alt["required"][0], name);
            assert_eq!(alt["properties"][name]["minItems"], 1);
            assert!(o["properties"][name].is_object(), "{name} is a property");
            assert!(
                o["properties"][name]["type"].as_str() == Some("array")
                    || o["properties"][name]["type"][0] == "array",
                "{name}: {}",
                o["properties"][name]
            );
        }
    }
}
