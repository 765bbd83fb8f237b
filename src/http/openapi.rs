//! The OpenAPI 3.1 document, generated from the code: record schemas come from the types'
//! `ToSchema` derives; the CRUD paths are generated per collection, as the router is.

use std::sync::OnceLock;

use store::Entity;
use store::model::{AssetData, CameraData, PerformerData, SessionData, TakeData, WorkData};
use utoipa::openapi::path::{HttpMethod, OperationBuilder, ParameterBuilder, ParameterIn};
use utoipa::openapi::request_body::RequestBodyBuilder;
use utoipa::openapi::response::ResponseBuilder;
use utoipa::openapi::schema::{AllOfBuilder, ArrayBuilder, ObjectBuilder, Schema, Type};
use utoipa::openapi::security::{Http, HttpAuthScheme, SecurityScheme};
use utoipa::openapi::{
    ComponentsBuilder, ContentBuilder, InfoBuilder, OpenApi, OpenApiBuilder, Paths, Ref, RefOr,
    Required,
};
use utoipa::{IntoParams, PartialSchema, ToSchema};

use super::error::Problem;
use super::resources::ListQuery;

fn json_ref(name: &str) -> utoipa::openapi::Content {
    ContentBuilder::new()
        .schema(Some(Ref::from_schema_name(name)))
        .build()
}

fn problem_response(description: &str) -> utoipa::openapi::Response {
    ResponseBuilder::new()
        .description(description)
        .content("application/problem+json", json_ref("Problem"))
        .build()
}

fn id_param(what: &str) -> utoipa::openapi::path::Parameter {
    ParameterBuilder::new()
        .name("id")
        .parameter_in(ParameterIn::Path)
        .required(Required::True)
        .description(Some(format!("Id of the {what} (UUID)")))
        .schema(Some(ObjectBuilder::new().schema_type(Type::String).format(
            Some(utoipa::openapi::SchemaFormat::KnownFormat(
                utoipa::openapi::KnownFormat::Uuid,
            )),
        )))
        .build()
}

/// Schemas of motions, which only jobs create: the record and its page.
fn components_motion(components: &mut Vec<(String, RefOr<Schema>)>) {
    use store::model::MotionInfo;
    components.push(("MotionInfo".to_owned(), MotionInfo::schema()));
    components.push((
        "MotionRecord".to_owned(),
        AllOfBuilder::new()
            .item(Ref::from_schema_name("RecordMeta"))
            .item(Ref::from_schema_name("MotionInfo"))
            .into(),
    ));
    components.push((
        "MotionPage".to_owned(),
        ObjectBuilder::new()
            .property(
                "items",
                utoipa::openapi::schema::ArrayBuilder::new()
                    .items(Ref::from_schema_name("MotionRecord")),
            )
            .property(
                "next_cursor",
                ObjectBuilder::new().schema_type(Type::String),
            )
            .required("items")
            .into(),
    ));
}

/// Paths and schemas of one collection.
fn collection<T: Entity + ToSchema>(
    paths: &mut Paths,
    components: &mut Vec<(String, RefOr<Schema>)>,
) {
    let data = T::name().to_string();
    let record = format!("{}Record", data.trim_end_matches("Data"));
    let page = format!("{}Page", data.trim_end_matches("Data"));
    components.push((data.clone(), T::schema()));
    components.push((
        record.clone(),
        AllOfBuilder::new()
            .item(Ref::from_schema_name("RecordMeta"))
            .item(Ref::from_schema_name(&data))
            .into(),
    ));
    components.push((
        page.clone(),
        ObjectBuilder::new()
            .property(
                "items",
                ArrayBuilder::new().items(Ref::from_schema_name(&record)),
            )
            .required("items")
            .property(
                "next_cursor",
                ObjectBuilder::new().schema_type(Type::String),
            )
            .into(),
    ));
    let base = format!("/api/v1/{}", T::TABLE);
    let name = T::NAME;
    let tag = T::TABLE;
    let ok = |desc: &str, schema: &str| {
        ResponseBuilder::new()
            .description(desc)
            .content("application/json", json_ref(schema))
            .build()
    };
    let body = |desc: &str, media: &str| {
        Some(
            RequestBodyBuilder::new()
                .description(Some(desc))
                .required(Some(Required::True))
                .content(media, json_ref(&data))
                .build(),
        )
    };
    paths.add_path_operation(
        &base,
        vec![HttpMethod::Get],
        OperationBuilder::new()
            .tag(tag)
            .operation_id(Some(format!("list_{}", T::TABLE)))
            .summary(Some(format!("List {}", T::TABLE)))
            .parameters(Some(ListQuery::into_params(|| Some(ParameterIn::Query))))
            .response("200", ok("One page", &page))
            .response("400", problem_response("Bad filter or cursor"))
            .response("401", problem_response("No or unknown token")),
    );
    paths.add_path_operation(
        &base,
        vec![HttpMethod::Post],
        OperationBuilder::new()
            .tag(tag)
            .operation_id(Some(format!("create_{name}")))
            .summary(Some(format!("Create a {name} (scope upload)")))
            .request_body(body("The new record", "application/json"))
            .response("201", ok("Created; ETag and Location set", &record))
            .response("400", problem_response("Malformed JSON"))
            .response("409", problem_response("Conflicts with a stored record"))
            .response("415", problem_response("Not JSON"))
            .response(
                "422",
                problem_response("Invalid fields, each named by JSON pointer"),
            ),
    );
    let item = format!("{base}/{{id}}");
    paths.add_path_operation(
        &item,
        vec![HttpMethod::Get],
        OperationBuilder::new()
            .tag(tag)
            .operation_id(Some(format!("get_{name}")))
            .parameter(id_param(name))
            .response("200", ok("The record; ETag is its version", &record))
            .response("404", problem_response("No such record")),
    );
    paths.add_path_operation(
        &item,
        vec![HttpMethod::Patch],
        OperationBuilder::new()
            .tag(tag)
            .operation_id(Some(format!("update_{name}")))
            .summary(Some(
                "JSON merge patch (RFC 7396); If-Match makes it conditional (scope upload)"
                    .to_owned(),
            ))
            .parameter(id_param(name))
            .request_body(body(
                "Fields to change; null removes an optional field",
                "application/merge-patch+json",
            ))
            .response("200", ok("Updated", &record))
            .response(
                "412",
                problem_response("If-Match does not match the current version"),
            )
            .response("422", problem_response("Invalid fields")),
    );
    paths.add_path_operation(
        &item,
        vec![HttpMethod::Delete],
        OperationBuilder::new()
            .tag(tag)
            .operation_id(Some(format!("delete_{name}")))
            .summary(Some(
                "Delete, with what belongs to it (scope admin)".to_owned(),
            ))
            .parameter(id_param(name))
            .response("204", ResponseBuilder::new().description("Deleted").build())
            .response("409", problem_response("Still referenced"))
            .response("412", problem_response("If-Match does not match")),
    );
}

/// `/api/v1/webhooks…` (scope admin).
fn webhook_paths(paths: &mut Paths) {
    let json = |desc: &str, schema: &str| {
        ResponseBuilder::new()
            .description(desc)
            .content("application/json", json_ref(schema))
            .build()
    };
    paths.add_path_operation(
        "/api/v1/webhooks",
        vec![HttpMethod::Post],
        OperationBuilder::new()
            .tag("webhooks")
            .operation_id(Some("create_webhook"))
            .summary(Some("Register a webhook (scope admin)".to_owned()))
            .description(Some(
                "When a job ends (succeeded, failed, dead, cancelled) the server POSTs a JSON event to `url`, \
                 signed with `Orchesis-Signature: t=<unix seconds>,v1=<hex HMAC-SHA256(secret, \"<t>.<body>\")>`; \
                 retried with exponential backoff; each attempt is logged. Delivery is at least once: receivers \
                 drop repeats by `Orchesis-Event-Id`."
                    .to_owned(),
            ))
            .request_body(Some(
                RequestBodyBuilder::new()
                    .required(Some(Required::True))
                    .content("application/json", json_ref("CreateWebhook"))
                    .build(),
            ))
            .response("201", json("Registered; the secret is shown this once", "CreatedWebhook"))
            .response(
                "422",
                problem_response("Bad URL (http/https only), secret, token or session"),
            ),
    );
    paths.add_path_operation(
        "/api/v1/webhooks",
        vec![HttpMethod::Get],
        OperationBuilder::new()
            .tag("webhooks")
            .operation_id(Some("list_webhooks"))
            .summary(Some(
                "List webhooks, never their secrets (scope admin)".to_owned(),
            ))
            .response(
                "200",
                ResponseBuilder::new()
                    .description("Webhooks with delivery counts")
                    .content(
                        "application/json",
                        ContentBuilder::new()
                            .schema(Some(
                                ArrayBuilder::new().items(Ref::from_schema_name("Webhook")),
                            ))
                            .build(),
                    )
                    .build(),
            ),
    );
    paths.add_path_operation(
        "/api/v1/webhooks/{id}",
        vec![HttpMethod::Get],
        OperationBuilder::new()
            .tag("webhooks")
            .operation_id(Some("get_webhook"))
            .parameter(id_param("webhook"))
            .response("200", json("The webhook, without its secret", "Webhook"))
            .response("404", problem_response("No such webhook")),
    );
    paths.add_path_operation(
        "/api/v1/webhooks/{id}",
        vec![HttpMethod::Delete],
        OperationBuilder::new()
            .tag("webhooks")
            .operation_id(Some("delete_webhook"))
            .summary(Some(
                "Delete a webhook, its pending events and its delivery log (scope admin)"
                    .to_owned(),
            ))
            .parameter(id_param("webhook"))
            .response("204", ResponseBuilder::new().description("Deleted").build())
            .response("404", problem_response("No such webhook")),
    );
    paths.add_path_operation(
        "/api/v1/webhooks/{id}/deliveries",
        vec![HttpMethod::Get],
        OperationBuilder::new()
            .tag("webhooks")
            .operation_id(Some("webhook_deliveries"))
            .summary(Some(
                "Delivery log: one entry per attempt, oldest first; `cursor`, `limit` (scope admin)"
                    .to_owned(),
            ))
            .parameter(id_param("webhook"))
            .response("200", json("Attempts with status code, error and times", "DeliveryLog"))
            .response("404", problem_response("No such webhook")),
    );
}

fn build() -> OpenApi {
    let mut paths = Paths::new();
    let mut schemas: Vec<(String, RefOr<Schema>)> = Vec::new();
    collection::<PerformerData>(&mut paths, &mut schemas);
    collection::<WorkData>(&mut paths, &mut schemas);
    collection::<SessionData>(&mut paths, &mut schemas);
    collection::<TakeData>(&mut paths, &mut schemas);
    collection::<CameraData>(&mut paths, &mut schemas);
    collection::<AssetData>(&mut paths, &mut schemas);

    let octets = |desc: &str| {
        Some(
            RequestBodyBuilder::new()
                .description(Some(desc))
                .content(
                    "application/offset+octet-stream",
                    ContentBuilder::new().build(),
                )
                .build(),
        )
    };
    let empty = |desc: &str| ResponseBuilder::new().description(desc).build();
    paths.add_path_operation(
        "/api/v1/uploads",
        vec![HttpMethod::Post],
        OperationBuilder::new()
            .tag("uploads")
            .operation_id(Some("tus_create"))
            .summary(Some("tus 1.0.0 creation (and creation-with-upload)".to_owned()))
            .description(Some(
                "Headers: Tus-Resumable: 1.0.0, Upload-Length, Upload-Metadata with `take` (required), `camera`, \
                 `kind`, `name` or `filename`, `filetype`, `sha256` (hex of the whole file, verified at the end)."
                    .to_owned(),
            ))
            .request_body(octets("Optional first chunk"))
            .response("201", empty("Created; Location names the upload"))
            .response("412", problem_response("Missing or unsupported Tus-Resumable"))
            .response("413", problem_response("Upload-Length above the limit"))
            .response("422", problem_response("Invalid metadata")),
    );
    paths.add_path_operation(
        "/api/v1/uploads",
        vec![HttpMethod::Options],
        OperationBuilder::new()
            .tag("uploads")
            .operation_id(Some("tus_options"))
            .response("204", empty("tus capabilities")),
    );
    let upload = "/api/v1/uploads/{id}";
    paths.add_path_operation(
        upload,
        vec![HttpMethod::Head],
        OperationBuilder::new()
            .tag("uploads")
            .operation_id(Some("tus_head"))
            .parameter(id_param("upload"))
            .response("200", empty("Upload-Offset = bytes durably stored"))
            .response("404", problem_response("No such upload"))
            .response("410", problem_response("Expired")),
    );
    paths.add_path_operation(
        upload,
        vec![HttpMethod::Get],
        OperationBuilder::new()
            .tag("uploads")
            .operation_id(Some("upload_status"))
            .parameter(id_param("upload"))
            .response(
                "200",
                ResponseBuilder::new()
                    .description("The upload and its offset")
                    .build(),
            ),
    );
    paths.add_path_operation(
        upload,
        vec![HttpMethod::Patch],
        OperationBuilder::new()
            .tag("uploads")
            .operation_id(Some("tus_patch"))
            .summary(Some(
                "Append at Upload-Offset; optional Upload-Checksum: sha256 <base64>".to_owned(),
            ))
            .parameter(id_param("upload"))
            .request_body(octets("The chunk"))
            .response(
                "204",
                empty("Stored; Upload-Offset is the new offset; Orchesis-Asset-Id once complete"),
            )
            .response(
                "409",
                problem_response("Wrong offset, or another request is writing"),
            )
            .response("410", problem_response("Expired"))
            .response(
                "415",
                problem_response("Not application/offset+octet-stream"),
            )
            .response(
                "460",
                problem_response("Checksum mismatch; the chunk was discarded"),
            )
            .response(
                "507",
                problem_response("Disk full; nothing partial became visible"),
            ),
    );
    paths.add_path_operation(
        upload,
        vec![HttpMethod::Delete],
        OperationBuilder::new()
            .tag("uploads")
            .operation_id(Some("tus_terminate"))
            .parameter(id_param("upload"))
            .response("204", empty("Terminated")),
    );
    paths.add_path_operation(
        "/api/v1/takes/{id}/assets/{name}",
        vec![HttpMethod::Put],
        OperationBuilder::new()
            .tag("uploads")
            .operation_id(Some("put_asset"))
            .summary(Some(
                "Store a small file, verified by Content-Digest (RFC 9530) or X-Checksum-Sha256"
                    .to_owned(),
            ))
            .parameter(id_param("take"))
            .parameter(
                ParameterBuilder::new()
                    .name("name")
                    .parameter_in(ParameterIn::Path)
                    .required(Required::True)
                    .description(Some("Asset name within the take (a plain file name)"))
                    .schema(Some(ObjectBuilder::new().schema_type(Type::String))),
            )
            .response(
                "201",
                ResponseBuilder::new()
                    .description("Stored")
                    .content("application/json", json_ref("AssetRecord"))
                    .build(),
            )
            .response(
                "200",
                ResponseBuilder::new()
                    .description("Same content already stored")
                    .content("application/json", json_ref("AssetRecord"))
                    .build(),
            )
            .response(
                "400",
                problem_response("Checksum missing, malformed or mismatched; nothing stored"),
            )
            .response("409", problem_response("Other content under this name"))
            .response("507", problem_response("Disk full")),
    );
    paths.add_path_operation(
        "/api/v1/assets/{id}/content",
        vec![HttpMethod::Get],
        OperationBuilder::new()
            .tag("assets")
            .operation_id(Some("download_asset"))
            .parameter(id_param("asset"))
            .response("200", empty("The bytes; Repr-Digest carries the SHA-256")),
    );
    components_motion(&mut schemas);
    paths.add_path_operation(
        "/api/v1/motions",
        vec![HttpMethod::Get],
        OperationBuilder::new()
            .tag("motions")
            .operation_id(Some("list_motions"))
            .summary(Some("List motions (made by import jobs from mocap assets); filter `take`, `q`, `cursor`, `limit`".to_owned()))
            .response(
                "200",
                ResponseBuilder::new()
                    .description("One page of motions")
                    .content("application/json", json_ref("MotionPage"))
                    .build(),
            ),
    );
    paths.add_path_operation(
        "/api/v1/motions/{id}",
        vec![HttpMethod::Get],
        OperationBuilder::new()
            .tag("motions")
            .operation_id(Some("get_motion"))
            .summary(Some(
                "The motion's record; or, with a suffix `.json`, `.bvh`, `.trc`, `.mcap` on the id \
                 (or an Accept of application/vnd.orchesis.motion+json, application/x-bvh, text/x-trc, \
                 application/x-mcap), the motion streamed in that format"
                    .to_owned(),
            ))
            .parameter(id_param("motion, optionally followed by .json, .bvh, .trc or .mcap"))
            .response(
                "200",
                ResponseBuilder::new()
                    .description("The record, or the export")
                    .content("application/json", json_ref("MotionRecord"))
                    .content("application/vnd.orchesis.motion+json", ContentBuilder::new().build())
                    .content("application/x-bvh", ContentBuilder::new().build())
                    .content("text/x-trc", ContentBuilder::new().build())
                    .content("application/x-mcap", ContentBuilder::new().build())
                    .build(),
            )
            .response("400", problem_response("Not a motion id, or an unknown format suffix"))
            .response("404", problem_response("No such motion"))
            .response("406", problem_response("The motion cannot be written in that format (e.g. marker positions as BVH)")),
    );
    let search_ok = ResponseBuilder::new()
        .description(
            "Hits, best first: motion, take, window (`t_start_ms`, `t_end_ms`, `start_beat`, `end_beat`), \
             `similarity` in [0, 1], `mirrored`, `tempo` and the matched `symbols`",
        )
        .content("application/json", ContentBuilder::new().build())
        .build();
    paths.add_path_operation(
        "/api/v1/search",
        vec![HttpMethod::Get],
        OperationBuilder::new()
            .tag("search")
            .operation_id(Some("search"))
            .summary(Some("Find motion by writing Laban symbols".to_owned()))
            .description(Some(
                "`q` is the query text, e.g. `right_arm: forward high 1, right middle 1 ; support: place low 2 \
                 @mirror @tempo=0.7..1.4 @top=20 @where tradition=huaihua`. Tracks are parallel and start together; \
                 durations are in beats (or `ms`)."
                    .to_owned(),
            ))
            .parameter(
                ParameterBuilder::new()
                    .name("q")
                    .parameter_in(ParameterIn::Query)
                    .required(Required::True)
                    .description(Some("The query text"))
                    .schema(Some(ObjectBuilder::new().schema_type(Type::String))),
            )
            .response("200", search_ok.clone())
            .response(
                "400",
                problem_response("The query does not parse: `position` and `expected` say where and what"),
            ),
    );
    paths.add_path_operation(
        "/api/v1/search",
        vec![HttpMethod::Post],
        OperationBuilder::new()
            .tag("search")
            .operation_id(Some("search_json"))
            .summary(Some("The same search, with the query as JSON".to_owned()))
            .request_body(Some(
                RequestBodyBuilder::new()
                    .required(Some(Required::True))
                    .description(Some(
                        "`{\"tracks\": [{\"part\": \"right_arm\", \"items\": [{\"sign\": \"direction\", \"dir\": \"forward\", \
                         \"level\": \"high\", \"duration\": {\"beats\": 1}}]}], \"mirror\": false, \"tempo\": null, \"tol\": null, \
                         \"top\": 20, \"filters\": []}`",
                    ))
                    .content("application/json", ContentBuilder::new().build())
                    .build(),
            ))
            .response("200", search_ok)
            .response("400", problem_response("Not a query, or a value out of range (`errors` names it)")),
    );
    paths.add_path_operation(
        "/api/v1/motions/{id}/{file}",
        vec![HttpMethod::Get],
        OperationBuilder::new()
            .tag("motions")
            .operation_id(Some("get_motion_score"))
            .summary(Some("The motion's Labanotation score: `file` is `score.json` (or `score`) or `score.svg`".to_owned()))
            .parameter(id_param("motion"))
            .parameter(
                ParameterBuilder::new()
                    .name("file")
                    .parameter_in(ParameterIn::Path)
                    .required(Required::True)
                    .description(Some("`score`, `score.json` or `score.svg`"))
                    .schema(Some(ObjectBuilder::new().schema_type(Type::String))),
            )
            .response(
                "200",
                ResponseBuilder::new()
                    .description("The score JSON, or the staff as SVG")
                    .content("application/json", ContentBuilder::new().build())
                    .content("image/svg+xml", ContentBuilder::new().build())
                    .build(),
            )
            .response("404", problem_response("No such motion, or no score yet")),
    );
    paths.add_path_operation(
        "/api/v1/motions/{id}",
        vec![HttpMethod::Delete],
        OperationBuilder::new()
            .tag("motions")
            .operation_id(Some("delete_motion"))
            .summary(Some("Delete a motion's record (scope admin)".to_owned()))
            .parameter(id_param("motion"))
            .response("204", empty("Deleted")),
    );
    paths.add_path_operation(
        "/api/v1/jobs",
        vec![HttpMethod::Post],
        OperationBuilder::new()
            .tag("jobs")
            .operation_id(Some("create_job"))
            .summary(Some("Enqueue a job (scope upload)".to_owned()))
            .description(Some(
                "An `estimate` job needs `take` and takes `EstimateParams` as `params`; it is planned from the take \
                 exactly as by `POST /api/v1/takes/{id}/estimate` (same checks and codes), its `inputs` found by \
                 the server."
                    .to_owned(),
            ))
            .request_body(Some(
                RequestBodyBuilder::new()
                    .required(Some(Required::True))
                    .content("application/json", json_ref("CreateJob"))
                    .build(),
            ))
            .response(
                "201",
                ResponseBuilder::new()
                    .description("Queued")
                    .content("application/json", json_ref("Job"))
                    .build(),
            )
            .response("422", problem_response("Unknown kind or bad parameters")),
    );
    paths.add_path_operation(
        "/api/v1/takes/{id}/estimate",
        vec![HttpMethod::Post],
        OperationBuilder::new()
            .tag("jobs")
            .operation_id(Some("estimate_take"))
            .summary(Some(
                "Estimate the take's 3D motion from its cameras: enqueue an `estimate` job (scope upload)"
                    .to_owned(),
            ))
            .description(Some(
                "Reads the take's cameras (their calibration; a calibration asset's import job makes them) and, per                  camera, one video, one image-sequence archive (zip, tar) or image-sequence frames (one asset per                  frame, in name order), optionally a clean plate (an `other` image of the camera named `…background…`,                  or `<camera>_background.png` without a camera) and OpenPose keypoints (`keypoints` assets, one JSON                  per frame). The body is optional. The job reports progress per frame (`stage` `tracking`), keeps a                  checkpoint every `chunk_frames` frames and resumes from it when retried; on success it stores a motion                  (motion JSON with a confidence per frame and joint), enqueues its `notate` job, and its result names                  `motion_id`, `frames`, `mean_confidence`, `evaluations`. What needs the media's bytes (decoding,                  frame counts, image sizes against the calibration) the job checks before any compute, failing at once                  with the camera named."
                    .to_owned(),
            ))
            .parameter(id_param("take"))
            .request_body(Some(
                RequestBodyBuilder::new()
                    .required(Some(Required::False))
                    .content("application/json", json_ref("EstimateParams"))
                    .build(),
            ))
            .response(
                "201",
                ResponseBuilder::new()
                    .description("Queued")
                    .content("application/json", json_ref("Job"))
                    .build(),
            )
            .response("400", problem_response("Malformed JSON (`malformed-json`) or take id (`invalid-path`)"))
            .response("404", problem_response("No such take (`not-found`)"))
            .response(
                "409",
                problem_response(
                    "The take cannot be estimated as it is: `take-without-fps`, `not-enough-cameras` (fewer than                      two cameras), `camera-without-media` (a camera has no video or image sequence),                      `unusable-media` (a camera has more than one source of frames, or clean plate, or a keypoint                      file that is not JSON)",
                ),
            )
            .response("415", problem_response("A body that is not JSON (`unsupported-media-type`)"))
            .response(
                "422",
                problem_response(
                    "Bad parameters, each named by JSON pointer (`invalid-field`, `unknown-field`; `/views/i` for a                      camera the take does not have)",
                ),
            ),
    );
    paths.add_path_operation(
        "/api/v1/jobs",
        vec![HttpMethod::Get],
        OperationBuilder::new()
            .tag("jobs")
            .operation_id(Some("list_jobs"))
            .summary(Some(
                "List jobs; filters `state`, `kind`, `take`; `cursor`, `limit`".to_owned(),
            ))
            .response("200", empty("Jobs in creation order")),
    );
    for (path, id, what) in [
        (
            "/api/v1/jobs/{id}",
            "get_job",
            "The job: state, attempts, progress, last error",
        ),
        (
            "/api/v1/jobs/{id}/result",
            "job_result",
            "The result of a succeeded job (409 before)",
        ),
        (
            "/api/v1/jobs/{id}/events",
            "job_events",
            "Server-Sent Events: `progress` on each change, `done` at the end",
        ),
    ] {
        paths.add_path_operation(
            path,
            vec![HttpMethod::Get],
            OperationBuilder::new()
                .tag("jobs")
                .operation_id(Some(id))
                .parameter(id_param("job"))
                .response("200", empty(what)),
        );
    }
    // The two read-only endpoints of the browser front end (`ui.rs`).
    paths.add_path_operation(
        "/api/v1/takes/{id}/media",
        vec![HttpMethod::Get],
        OperationBuilder::new()
            .tag("takes")
            .operation_id(Some("take_media"))
            .summary(Some("A take's cameras, motions and media per camera, in one answer".to_owned()))
            .parameter(id_param("take"))
            .parameter(
                ParameterBuilder::new()
                    .name("frames")
                    .parameter_in(ParameterIn::Query)
                    .description(Some("`false`: frame counts only, without the frame asset ids"))
                    .schema(Some(ObjectBuilder::new().schema_type(Type::Boolean))),
            )
            .response(
                "200",
                empty("`take`, `cameras`, `motions`, `views` (per camera: its `video`, or the `frames` of its image sequence in name order), `assets` (all but frames), `thumbnail`"),
            )
            .response("404", problem_response("No such take")),
    );
    paths.add_path_operation(
        "/api/v1/access",
        vec![HttpMethod::Get],
        OperationBuilder::new()
            .tag("tokens")
            .operation_id(Some("access"))
            .summary(Some("Whether anonymous read is on and what the presented token may do (always 200)".to_owned()))
            .response("200", empty("`anonymous_read`, `token` (`none`, `valid` or `invalid`), `scope` (the highest granted)")),
    );
    paths.add_path_operation(
        "/api/v1/jobs/{id}/cancel",
        vec![HttpMethod::Post],
        OperationBuilder::new()
            .tag("jobs")
            .operation_id(Some("cancel_job"))
            .parameter(id_param("job"))
            .response(
                "200",
                empty("Cancelled (a running job stops at its next heartbeat)"),
            )
            .response("409", problem_response("Already finished")),
    );
    paths.add_path_operation(
        "/api/v1/jobs/{id}/retry",
        vec![HttpMethod::Post],
        OperationBuilder::new()
            .tag("jobs")
            .operation_id(Some("retry_job"))
            .summary(Some(
                "Run a failed, dead or cancelled job again, with fresh attempts (scope upload)"
                    .to_owned(),
            ))
            .parameter(id_param("job"))
            .response("200", empty("Queued again"))
            .response(
                "409",
                problem_response("The job is queued, running or succeeded"),
            ),
    );
    paths.add_path_operation(
        "/api/v1/tokens",
        vec![HttpMethod::Get, HttpMethod::Post],
        OperationBuilder::new()
            .tag("tokens")
            .summary(Some("List or create tokens (scope admin)".to_owned()))
            .response("200", empty("Tokens")),
    );
    paths.add_path_operation(
        "/api/v1/tokens/{id}/revoke",
        vec![HttpMethod::Post],
        OperationBuilder::new()
            .tag("tokens")
            .parameter(id_param("token"))
            .response("200", empty("Revoked")),
    );
    webhook_paths(&mut paths);
    for (path, what) in [
        ("/healthz", "Process is up"),
        ("/readyz", "Database and blob store usable"),
        ("/metrics", "Prometheus metrics"),
        ("/api/v1/audit", "Audit log (scope admin)"),
    ] {
        paths.add_path_operation(
            path,
            vec![HttpMethod::Get],
            OperationBuilder::new()
                .tag("operations")
                .response("200", empty(what)),
        );
    }

    let meta = ObjectBuilder::new()
        .property(
            "id",
            ObjectBuilder::new().schema_type(Type::String).format(Some(
                utoipa::openapi::SchemaFormat::KnownFormat(utoipa::openapi::KnownFormat::Uuid),
            )),
        )
        .property("version", ObjectBuilder::new().schema_type(Type::Integer))
        .property("created_at", store::model::Timestamp::schema())
        .property("updated_at", store::model::Timestamp::schema())
        .required("id")
        .required("version")
        .required("created_at")
        .required("updated_at");
    let mut components = ComponentsBuilder::new()
        .schema("RecordMeta", meta)
        .schema_from::<Problem>()
        .security_scheme(
            "bearer",
            SecurityScheme::Http(Http::new(HttpAuthScheme::Bearer)),
        );
    for (name, schema) in schemas {
        components = components.schema(name, schema);
    }
    let mut nested = Vec::new();
    <Problem as ToSchema>::schemas(&mut nested);
    nested.push((
        "Job".to_owned(),
        <store::jobs::Job as PartialSchema>::schema(),
    ));
    nested.push((
        "CreateJob".to_owned(),
        <super::jobs::CreateJob as PartialSchema>::schema(),
    ));
    nested.push((
        "EstimateParams".to_owned(),
        <crate::worker::estimate::EstimateParams as PartialSchema>::schema(),
    ));
    <store::jobs::Job as ToSchema>::schemas(&mut nested);
    for (name, schema) in [
        (
            "Webhook",
            <store::webhooks::Webhook as PartialSchema>::schema(),
        ),
        (
            "CreateWebhook",
            <super::webhooks::CreateWebhook as PartialSchema>::schema(),
        ),
        (
            "CreatedWebhook",
            <super::webhooks::CreatedWebhook as PartialSchema>::schema(),
        ),
        (
            "DeliveryLog",
            <super::webhooks::DeliveryLog as PartialSchema>::schema(),
        ),
    ] {
        nested.push((name.to_owned(), schema));
    }
    <store::webhooks::Webhook as ToSchema>::schemas(&mut nested);
    <super::webhooks::DeliveryLog as ToSchema>::schemas(&mut nested);
    <CameraData as ToSchema>::schemas(&mut nested);
    <AssetData as ToSchema>::schemas(&mut nested);
    for (name, schema) in nested {
        components = components.schema(name, schema);
    }
    OpenApiBuilder::new()
        .info(
            InfoBuilder::new()
                .title("Orchesis")
                .version(env!("CARGO_PKG_VERSION"))
                .description(Some("Archive server for dance and movement arts. Authenticate with `Authorization: Bearer orc_…`.")),
        )
        .paths(paths)
        .components(Some(components.build()))
        .security(Some(vec![utoipa::openapi::security::SecurityRequirement::new("bearer", Vec::<String>::new())]))
        .build()
}

/// The document as JSON, built once.
pub fn document_json() -> String {
    static DOC: OnceLock<String> = OnceLock::new();
    DOC.get_or_init(|| build().to_pretty_json().unwrap_or_else(|_| "{}".to_owned()))
        .clone()
}
