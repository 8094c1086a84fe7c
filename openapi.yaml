openapi: 3.1.0
info:
  title: avrecon
  version: 0.1.0
  summary: 3D reconstruction from 360° stereo pairs, microphone-array impulse responses and imaging sonar.
  description: |
    Upload a capture as `multipart/form-data` (a `manifest` JSON part plus file parts), poll the job
    or follow its Server-Sent Events, then fetch the result JSON, the glTF binary model and every
    intermediate artifact.

    Errors are RFC 9457 problem objects (`application/problem+json`) with an `errors` list naming
    the multipart part (`top`, `rir[3]`, `frame[1]`) or JSON pointer into the manifest
    (`/views/0/pose/rotation`) at fault. Problem `type`s are relative URIs `/problems/{slug}`:
    `invalid-input`, `malformed-manifest`, `malformed-multipart`, `bad-request`, `too-large`,
    `unsupported-media-type`, `idempotency-key-reused`, `queue-full`, `not-found`,
    `method-not-allowed`, `job-not-succeeded`, `job-final`, `range-not-satisfiable`, `not-ready`,
    `unauthorized`, `too-many-uploads`, `upload-timeout`, `insufficient-storage`, `internal`; in a failed job's `error` also `reconstruction-failed`, `pipeline-panic`,
    `worker-lost`, `no-result`, `storage`, `kind-unavailable`.

    Frames and units are those of SPEC §1: right-handed, metres, degrees only in fields named `*_deg`.

    Auth is optional (`AVRECON_TOKENS`, a file of `name:secret` lines). With it on, every `/v1`
    call needs `Authorization: Bearer <secret>` and answers 401 without a known token; each token
    sees and touches only the jobs it created (another token's job is a 404). `/metrics` needs a
    token unless `AVRECON_METRICS_PUBLIC=true`; `/healthz` and `/readyz` are open unless
    `AVRECON_HEALTH_PUBLIC=false`; `/`, its static files and this document are always open.
    CORS is off unless `AVRECON_CORS_ORIGINS` lists origins.

    Binary responses are in their own media types: `model/gltf-binary` (`model.glb`), `image/png`,
    `application/x-ply`, `audio/wav`. Generated clients: openapi-typescript takes this document as
    it is; openapi-python-client needs its `content_type_overrides` to read those media types as
    bytes (`application/octet-stream`) and `application/yaml` as text, as in the repository's
    `tests/clients/openapi-python-client.yaml`.
  license:
    name: MIT
servers:
  - url: http://127.0.0.1:8080
security:
  - {}
  - bearer: []
tags:
  - name: jobs
  - name: outputs
  - name: operations
  - name: examples
paths:
  /v1/jobs:
    post:
      tags: [jobs]
      operationId: createJob
      summary: Upload a capture and queue a reconstruction job.
      description: |
        Parts are streamed to disk while their size is counted, validated from their headers
        (image dimensions, WAV format, ARIS headers; no pixel is decoded), then stored with the job
        in one transaction. A repeated request with the same `Idempotency-Key` and the same bytes
        returns the same job (with `Idempotent-Replayed: true`); the same key with other bytes is
        refused with 422.
      parameters:
        - name: Idempotency-Key
          in: header
          required: false
          description: 1–255 visible ASCII characters chosen by the client.
          schema: { type: string, minLength: 1, maxLength: 255 }
      requestBody:
        required: true
        content:
          multipart/form-data:
            schema:
              type: object
              required: [manifest]
              properties:
                manifest:
                  description: The job manifest, JSON (RoomManifest or SonarManifest).
                  oneOf:
                    - $ref: '#/components/schemas/RoomManifest'
                    - $ref: '#/components/schemas/SonarManifest'
                top: { type: string, format: binary, description: "Room: upper equirectangular image, PNG or JPEG, 2:1." }
                bottom: { type: string, format: binary, description: "Room: lower image, same size as top." }
                rir:
                  description: "Room: one multichannel WAV (channel k = mic k) or one mono WAV per mic, repeated in mic order. PCM 16/24/32-bit or IEEE float 32/64-bit, plain or WAVE_FORMAT_EXTENSIBLE (RF64 too)."
                  type: array
                  items: { type: string, format: binary }
                recording: { type: string, format: binary, description: "Room: raw multichannel recording of the sweep (instead of rir)." }
                sweep: { type: string, format: binary, description: "Room: the mono excitation sweep played during the recording." }
                frame:
                  description: "Sonar: one part per frame, a grey 8/16-bit PNG or TIFF polar image (row 0 nearest range, column 0 leftmost beam) or an ARIS .aris recording."
                  type: array
                  items: { type: string, format: binary }
            encoding:
              manifest: { contentType: application/json }
      responses:
        '503': { $ref: '#/components/responses/Unavailable' }
        '202':
          description: Accepted and queued (or the earlier job of a replayed idempotent request).
          headers:
            Location: { description: The job's URL., schema: { type: string } }
            Idempotent-Replayed: { description: '`true` when this is an earlier job returned for a repeated request.', schema: { type: string } }
          content:
            application/json:
              schema: { $ref: '#/components/schemas/Job' }
          links:
            getJob: { $ref: '#/components/links/GetJob' }
            jobEvents: { $ref: '#/components/links/JobEvents' }
            getResult: { $ref: '#/components/links/GetResult' }
            getModel: { $ref: '#/components/links/GetModel' }
            listArtifacts: { $ref: '#/components/links/ListArtifacts' }
            cancelJob: { $ref: '#/components/links/CancelJob' }
            deleteJob: { $ref: '#/components/links/DeleteJob' }
        '400': { $ref: '#/components/responses/Problem' }
        '401': { $ref: '#/components/responses/Unauthorized' }
        '408':
          description: The upload stalled (nothing for `upload_stall_seconds`) or took longer than `upload_timeout_seconds`.
          content:
            application/problem+json:
              schema: { $ref: '#/components/schemas/Problem' }
        '413': { $ref: '#/components/responses/Problem' }
        '415': { $ref: '#/components/responses/Problem' }
        '422': { $ref: '#/components/responses/Problem' }
        '429':
          description: The queue is full (`queue-full`) or `max_concurrent_uploads` uploads are being received (`too-many-uploads`).
          headers:
            Retry-After: { description: Seconds to wait., schema: { type: integer } }
          content:
            application/problem+json:
              schema: { $ref: '#/components/schemas/Problem' }
        '507':
          description: The data folder's disk has less free space than `min_free_bytes`; nothing was stored.
          headers:
            Retry-After: { description: Seconds to wait., schema: { type: integer } }
          content:
            application/problem+json:
              schema: { $ref: '#/components/schemas/Problem' }
    get:
      tags: [jobs]
      operationId: listJobs
      summary: List jobs, newest first.
      parameters:
        - { name: status, in: query, required: false, schema: { $ref: '#/components/schemas/JobStatus' } }
        - { name: kind, in: query, required: false, schema: { type: string } }
        - { name: limit, in: query, required: false, description: Page size (default 20)., schema: { type: integer, minimum: 1, maximum: 100 } }
        - { name: cursor, in: query, required: false, description: '`next_cursor` of the previous page (opaque).', schema: { type: string } }
      responses:
        '503': { $ref: '#/components/responses/Unavailable' }
        '200':
          description: One page of jobs.
          content:
            application/json:
              schema: { $ref: '#/components/schemas/JobPage' }
          links:
            getFirstJob: { operationId: getJob, parameters: { id: '$response.body#/items/0/id' } }
        '400': { $ref: '#/components/responses/Problem' }
  /v1/jobs/{id}:
    parameters:
      - $ref: '#/components/parameters/JobId'
    get:
      tags: [jobs]
      operationId: getJob
      summary: The job.
      responses:
        '503': { $ref: '#/components/responses/Unavailable' }
        '200':
          description: The job.
          content:
            application/json:
              schema: { $ref: '#/components/schemas/Job' }
          links:
            getResult: { $ref: '#/components/links/GetResult' }
            getModel: { $ref: '#/components/links/GetModel' }
            listArtifacts: { $ref: '#/components/links/ListArtifacts' }
        '404': { $ref: '#/components/responses/Problem' }
    delete:
      tags: [jobs]
      operationId: deleteJob
      summary: Delete the job, its inputs and artifacts (a running job is stopped).
      responses:
        '503': { $ref: '#/components/responses/Unavailable' }
        '204': { description: Deleted. }
        '404': { $ref: '#/components/responses/Problem' }
  /v1/jobs/{id}/cancel:
    parameters:
      - $ref: '#/components/parameters/JobId'
    post:
      tags: [jobs]
      operationId: cancelJob
      summary: Cancel a queued job at once, or a running one at its next check.
      responses:
        '503': { $ref: '#/components/responses/Unavailable' }
        '202':
          description: Cancelled (queued job) or cancel requested (running job; `cancel_requested` is true until it stops).
          content:
            application/json:
              schema: { $ref: '#/components/schemas/Job' }
        '404': { $ref: '#/components/responses/Problem' }
        '409': { $ref: '#/components/responses/Problem' }
  /v1/jobs/{id}/events:
    parameters:
      - $ref: '#/components/parameters/JobId'
    get:
      tags: [jobs]
      operationId: jobEvents
      summary: Server-Sent Events with a Job snapshot on every change.
      description: |
        Each event is `event: job` with `data:` a Job JSON. The first event is the job as it is now;
        then one on every change of status, stage or progress. The stream closes after the final
        state (succeeded, failed or cancelled), or when the job is deleted.
      responses:
        '503': { $ref: '#/components/responses/Unavailable' }
        '200':
          description: 'An event stream: `event: job` events whose `data` is a Job JSON, and `:` keep-alive comments.'
          content:
            text/event-stream:
              schema:
                description: 'Read event by event, each is a JobEvent; a client that reads the whole body (a generated one, once the stream has closed) gets the text of the stream.'
                anyOf:
                  - $ref: '#/components/schemas/JobEvent'
                  - type: string
        '404': { $ref: '#/components/responses/Problem' }
  /v1/jobs/{id}/result:
    parameters:
      - $ref: '#/components/parameters/JobId'
    get:
      tags: [outputs]
      operationId: getResult
      summary: The result JSON of a succeeded job.
      responses:
        '503': { $ref: '#/components/responses/Unavailable' }
        '200':
          description: The result (RoomResult or SonarResult), with ETag.
          headers:
            ETag: { $ref: '#/components/headers/ETag' }
          content:
            application/json:
              schema:
                oneOf:
                  - $ref: '#/components/schemas/RoomResult'
                  - $ref: '#/components/schemas/SonarResult'
        '304': { description: Not modified (If-None-Match matched). }
        '404': { $ref: '#/components/responses/Problem' }
        '409': { $ref: '#/components/responses/Problem' }
  /v1/jobs/{id}/model.glb:
    parameters:
      - $ref: '#/components/parameters/JobId'
    get:
      tags: [outputs]
      operationId: getModel
      summary: The glTF 2.0 binary model of a succeeded job.
      description: |
        One node per element, named `boundary:-x`, `cuboid:3`, `plane:7`, `reflector:2`, `point:5`,
        `sensor:top_camera`, `sensor:array`, `sensor:source`, `sensor:view0`…, with the element's JSON
        in the node's `extras`, under a root node `avrecon:z_up` that turns the z-up room frame into
        glTF's y-up. Supports ETag and Range like artifacts.
      parameters:
        - $ref: '#/components/parameters/Range'
        - $ref: '#/components/parameters/IfNoneMatch'
      responses:
        '503': { $ref: '#/components/responses/Unavailable' }
        '200':
          description: The model.
          headers:
            ETag: { $ref: '#/components/headers/ETag' }
          content:
            model/gltf-binary:
              schema: { type: string, format: binary }
        '206':
          description: The requested byte range.
          headers:
            Content-Range: { schema: { type: string }, description: '`bytes start-end/length`' }
          content:
            model/gltf-binary:
              schema: { type: string, format: binary }
        '304': { description: Not modified. }
        '404': { $ref: '#/components/responses/Problem' }
        '409': { $ref: '#/components/responses/Problem' }
        '416': { $ref: '#/components/responses/Problem' }
  /v1/jobs/{id}/artifacts:
    parameters:
      - $ref: '#/components/parameters/JobId'
    get:
      tags: [outputs]
      operationId: listArtifacts
      summary: Every artifact of the job so far, in the order written.
      responses:
        '503': { $ref: '#/components/responses/Unavailable' }
        '200':
          description: The artifacts (a running job lists what it has written so far).
          content:
            application/json:
              schema:
                type: array
                items: { $ref: '#/components/schemas/Artifact' }
          links:
            getFirstArtifact: { operationId: getArtifact, parameters: { id: '$request.path.id', name: '$response.body#/0/name' } }
        '404': { $ref: '#/components/responses/Problem' }
  /v1/jobs/{id}/artifacts/{name}:
    parameters:
      - $ref: '#/components/parameters/JobId'
      - { name: name, in: path, required: true, schema: { type: string }, description: 'Artifact name, e.g. `disparity.png`.' }
    get:
      tags: [outputs]
      operationId: getArtifact
      summary: Download one artifact, with ETag (its SHA-256) and single byte ranges.
      parameters:
        - $ref: '#/components/parameters/Range'
        - $ref: '#/components/parameters/IfNoneMatch'
        - { name: If-Range, in: header, required: false, schema: { type: string }, description: An ETag; the Range applies only if it still matches. }
      responses:
        '503': { $ref: '#/components/responses/Unavailable' }
        '200':
          description: 'The whole artifact, in the media type its listing gives: `image/png` (images and overlays), `model/gltf-binary` (`model.glb`), `application/x-ply` (`points.ply`) or `application/json` (`result.json`, `elevation_profiles.json`).'
          headers:
            ETag: { $ref: '#/components/headers/ETag' }
            Accept-Ranges: { schema: { type: string, const: bytes } }
          content:
            image/png: { schema: { type: string, format: binary } }
            model/gltf-binary: { schema: { type: string, format: binary } }
            application/x-ply: { schema: { type: string, format: binary } }
            application/json: { schema: { description: 'A JSON document (`result.json`: the RoomResult or SonarResult).' } }
        '206':
          description: "The requested byte range, in the artifact's media type. A JSON artifact is always sent whole (200): a byte range of it would not be JSON."
          headers:
            Content-Range: { schema: { type: string }, description: '`bytes start-end/length`' }
          content:
            image/png: { schema: { type: string, format: binary } }
            model/gltf-binary: { schema: { type: string, format: binary } }
            application/x-ply: { schema: { type: string, format: binary } }
        '304': { description: Not modified. }
        '404': { $ref: '#/components/responses/Problem' }
        '416': { $ref: '#/components/responses/Problem' }
  /v1/info:
    get:
      tags: [operations]
      operationId: getInfo
      summary: Version, kinds, workers, queue depth, database size and every limit.
      responses:
        '503': { $ref: '#/components/responses/Unavailable' }
        '200':
          description: Service facts.
          content:
            application/json:
              schema: { $ref: '#/components/schemas/Info' }
  /healthz:
    get:
      tags: [operations]
      operationId: healthz
      summary: Liveness — the process answers.
      responses:
        '200':
          description: Alive.
          content:
            application/json:
              schema: { $ref: '#/components/schemas/Health' }
  /readyz:
    get:
      tags: [operations]
      operationId: readyz
      summary: Readiness — the database answers.
      responses:
        '200':
          description: Ready.
          content:
            application/json:
              schema: { $ref: '#/components/schemas/Health' }
        '503': { $ref: '#/components/responses/Problem' }
  /metrics:
    get:
      tags: [operations]
      operationId: metrics
      summary: Prometheus text exposition.
      description: |
        `avrecon_jobs{status}`, `avrecon_queue_depth`, `avrecon_workers`, `avrecon_workers_busy`,
        `avrecon_database_bytes`, `avrecon_jobs_finished_total{kind,status}`,
        `avrecon_stage_duration_seconds{kind,stage}` (histogram) and
        `avrecon_http_request_duration_seconds{method,route,status}` (histogram).
      responses:
        '503': { $ref: '#/components/responses/Unavailable' }
        '200':
          description: Metrics.
          content:
            text/plain:
              schema: { type: string }
  /openapi.yaml:
    get:
      tags: [operations]
      operationId: openapi
      summary: This document.
      responses:
        '200':
          description: OpenAPI 3.1 YAML.
          content:
            application/yaml:
              schema:
                description: 'This document: a YAML mapping, or its text to a client that does not parse YAML.'
                anyOf:
                  - { type: object, additionalProperties: true }
                  - { type: string }
  /:
    get:
      tags: [operations]
      operationId: index
      summary: The browser page.
      responses:
        '200':
          description: HTML.
          content:
            text/html:
              schema: { type: string }
  /static/{path}:
    parameters:
      - { name: path, in: path, required: true, schema: { type: string }, example: style.css, description: 'A file of the page, may contain `/`: `app.js`, `style.css`, `vendor/three/build/three.module.js`, …' }
    get:
      tags: [operations]
      operationId: getStaticFile
      summary: A file of the browser page (scripts, style sheet, the vendored three.js and its licence), embedded in the binary.
      description: Our own files are served with `Cache-Control` `no-cache`, the vendored library with `public, max-age=86400`; both carry an ETag.
      parameters:
        - $ref: '#/components/parameters/IfNoneMatch'
      responses:
        '200':
          description: The file, in its media type (`text/javascript`, `text/css`, `text/plain`).
          headers:
            ETag: { $ref: '#/components/headers/ETag' }
            Cache-Control: { schema: { type: string } }
          content:
            text/javascript: { schema: { type: string } }
            text/css: { schema: { type: string } }
            text/plain: { schema: { type: string } }
        '304': { description: Not modified. }
        '404': { $ref: '#/components/responses/Problem' }
  /v1/examples:
    get:
      tags: [examples]
      operationId: listExamples
      summary: The built-in example scenes, with their synthesised capture files.
      description: |
        The service renders each example's capture itself (deterministic, seeded), the same files
        `avrecon synth` writes: the manifest (with the truth inlined), the capture parts and `truth.json`.
      responses:
        '503': { $ref: '#/components/responses/Unavailable' }
        '200':
          description: The examples.
          content:
            application/json:
              schema: { $ref: '#/components/schemas/ExampleList' }
          links:
            getFirstExampleFile: { operationId: getExampleFile, parameters: { name: '$response.body#/0/name', file: '$response.body#/0/files/0/name' } }
            runFirstExample: { operationId: runExample, parameters: { name: '$response.body#/0/name' } }
  /v1/examples/{name}/{file}:
    parameters:
      - { name: name, in: path, required: true, schema: { type: string }, example: sonar-prism-3views, description: 'Example name, e.g. `sonar-prism-3views`.' }
      - { name: file, in: path, required: true, schema: { type: string }, example: frame_0.png, description: 'File name, e.g. `frame_0.png`, `rir.wav`, `manifest.json`.' }
    get:
      tags: [examples]
      operationId: getExampleFile
      summary: Download one synthesised file of an example (as an attachment).
      responses:
        '503': { $ref: '#/components/responses/Unavailable' }
        '200':
          description: 'The file, in its media type: `image/png` (sonar frames), `audio/wav` (`rir.wav`) or `application/json` (`manifest.json`, `truth.json`).'
          headers:
            Content-Disposition: { schema: { type: string } }
          content:
            image/png: { schema: { type: string, format: binary } }
            audio/wav: { schema: { type: string, format: binary } }
            application/json: { schema: { description: 'The manifest (RoomManifest or SonarManifest) or the scene''s truth.json.' } }
        '404': { $ref: '#/components/responses/Problem' }
        '405':
          description: '`jobs` is not a file: it is the run endpoint, which takes `POST` only.'
          content:
            application/problem+json:
              schema: { $ref: '#/components/schemas/Problem' }
  /v1/examples/{name}/jobs:
    parameters:
      - { name: name, in: path, required: true, schema: { type: string }, example: sonar-prism-3views, description: 'Example name, e.g. `sonar-prism-3views`.' }
    post:
      tags: [examples]
      operationId: runExample
      summary: Run a demo job from the example's synthesised capture (no body).
      description: The capture goes through the same validation and queue as an upload to `POST /v1/jobs`.
      responses:
        '503': { $ref: '#/components/responses/Unavailable' }
        '202':
          description: The job was queued.
          headers:
            Location: { schema: { type: string } }
          content:
            application/json:
              schema: { $ref: '#/components/schemas/Job' }
          links:
            getJob: { $ref: '#/components/links/GetJob' }
            jobEvents: { $ref: '#/components/links/JobEvents' }
            getResult: { $ref: '#/components/links/GetResult' }
            getModel: { $ref: '#/components/links/GetModel' }
            listArtifacts: { $ref: '#/components/links/ListArtifacts' }
            cancelJob: { $ref: '#/components/links/CancelJob' }
            deleteJob: { $ref: '#/components/links/DeleteJob' }
        '404': { $ref: '#/components/responses/Problem' }
        '429': { $ref: '#/components/responses/Problem' }
        '507': { $ref: '#/components/responses/Problem' }
components:
  parameters:
    JobId:
      name: id
      in: path
      required: true
      description: A job id (UUID). Anything else is a 404.
      schema: { type: string }
    Range:
      name: Range
      in: header
      required: false
      description: 'One byte range: `bytes=0-99`, `bytes=100-`, `bytes=-100`. Several ranges get the whole body.'
      schema: { type: string }
    IfNoneMatch:
      name: If-None-Match
      in: header
      required: false
      schema: { type: string }
  headers:
    ETag:
      description: Quoted SHA-256 (hex) of the bytes.
      schema: { type: string }
  links:
    GetJob: { operationId: getJob, parameters: { id: '$response.body#/id' } }
    JobEvents: { operationId: jobEvents, parameters: { id: '$response.body#/id' } }
    GetResult: { operationId: getResult, parameters: { id: '$response.body#/id' } }
    GetModel: { operationId: getModel, parameters: { id: '$response.body#/id' } }
    ListArtifacts: { operationId: listArtifacts, parameters: { id: '$response.body#/id' } }
    CancelJob: { operationId: cancelJob, parameters: { id: '$response.body#/id' } }
    DeleteJob: { operationId: deleteJob, parameters: { id: '$response.body#/id' } }
  securitySchemes:
    bearer:
      type: http
      scheme: bearer
      description: Only when the service runs with `AVRECON_TOKENS`.
  responses:
    Problem:
      description: An RFC 9457 problem.
      content:
        application/problem+json:
          schema: { $ref: '#/components/schemas/Problem' }
    Unavailable:
      description: The database cannot be reached just now (`database-unavailable`); nothing was changed. Retry after `Retry-After` seconds.
      headers:
        Retry-After: { description: Seconds to wait., schema: { type: integer } }
      content:
        application/problem+json:
          schema: { $ref: '#/components/schemas/Problem' }
    Unauthorized:
      description: Auth is on and the request carries no known bearer token.
      headers:
        WWW-Authenticate: { schema: { type: string } }
      content:
        application/problem+json:
          schema: { $ref: '#/components/schemas/Problem' }
  schemas:
    ExampleFile:
      type: object
      additionalProperties: false
      required: [name, part, media_type, bytes, href]
      properties:
        name: { type: string, description: 'As `avrecon synth` names it: `frame_0.png`, `rir.wav`, `manifest.json`, `truth.json`.' }
        part: { type: [string, 'null'], description: 'The multipart part to upload it as (`manifest`, `frame`, `rir`, `top`, `bottom`); null for `truth.json`, which the manifest already carries.' }
        media_type: { type: string }
        bytes: { type: integer, minimum: 0 }
        href: { type: string }
    Example:
      type: object
      additionalProperties: false
      required: [name, kind, title, files, links]
      properties:
        name: { type: string }
        kind: { type: string, description: '`sonar` or `room`.' }
        title: { type: string }
        files:
          type: array
          items: { $ref: '#/components/schemas/ExampleFile' }
        links:
          type: object
          additionalProperties: false
          required: [jobs]
          properties:
            jobs: { type: string, description: '`POST` here to run a demo job from this example.' }
    ExampleList:
      type: array
      items: { $ref: '#/components/schemas/Example' }
    JobStatus:
      type: string
      enum: [queued, running, succeeded, failed, cancelled]
    FieldError:
      type: object
      additionalProperties: false
      required: [field, message]
      properties:
        field: { type: string, description: 'A multipart part (`top`, `rir[3]`), a JSON pointer into the manifest (`/audio/array`), a query parameter or a header.' }
        message: { type: string }
    Problem:
      type: object
      additionalProperties: false
      required: [type, title, status, detail, errors]
      properties:
        type: { type: string, description: '`/problems/{slug}`' }
        title: { type: string }
        status: { type: integer, minimum: 100, maximum: 599 }
        detail: { type: string }
        errors:
          type: array
          items: { $ref: '#/components/schemas/FieldError' }
    JobLinks:
      type: object
      additionalProperties: false
      required: [self, events, result, model, artifacts]
      properties:
        self: { type: string }
        events: { type: string }
        result: { type: string }
        model: { type: string }
        artifacts: { type: string }
    Job:
      type: object
      additionalProperties: false
      required: [id, kind, name, status, stage, progress, created_at, started_at, finished_at, attempts, cancel_requested, error, links]
      properties:
        id: { type: string, format: uuid }
        kind: { type: string, description: '`room` or `sonar`.' }
        name: { type: [string, 'null'] }
        status: { $ref: '#/components/schemas/JobStatus' }
        stage: { type: string, description: 'Current pipeline stage (`queued`, `starting`, then the kind''s stages: validate, decode, align, stereo, depth, segment, planes, cuboids, labels, read_audio, deconvolve, preprocess, beamform, peaks, reflectors, fuse, features, associate, triangulate, refine, export).' }
        progress: { type: number, minimum: 0, maximum: 1 }
        created_at: { type: string, format: date-time }
        started_at: { type: [string, 'null'], format: date-time }
        finished_at: { type: [string, 'null'], format: date-time }
        attempts: { type: integer, minimum: 0, description: Times a worker has claimed the job (more than 1 after a worker died). }
        cancel_requested: { type: boolean }
        error:
          description: The problem that failed the job, or null.
          oneOf:
            - { type: 'null' }
            - $ref: '#/components/schemas/Problem'
        links: { $ref: '#/components/schemas/JobLinks' }
    JobEvent:
      type: object
      description: 'One Server-Sent Event of `GET /v1/jobs/{id}/events` (its fields as the event stream format defines them).'
      required: [event, data]
      properties:
        event: { type: string, const: job }
        data:
          type: string
          description: A Job, JSON.
          contentMediaType: application/json
          contentSchema: { $ref: '#/components/schemas/Job' }
        id: { type: string }
        retry: { type: integer }
    JobPage:
      type: object
      additionalProperties: false
      required: [items, next_cursor]
      properties:
        items:
          type: array
          items: { $ref: '#/components/schemas/Job' }
        next_cursor: { type: [string, 'null'], description: Pass as `cursor` for the next page; null on the last page. }
    Artifact:
      type: object
      additionalProperties: false
      required: [name, media_type, bytes, sha256, stage]
      properties:
        name: { type: string }
        media_type: { type: string }
        bytes: { type: integer, minimum: 0 }
        sha256: { type: string, pattern: '^[0-9a-f]{64}$' }
        stage: { type: string }
    Limits:
      type: object
      additionalProperties: false
      required: [max_upload_bytes, max_part_bytes, max_manifest_bytes, max_parts, max_image_pixels, max_channels, max_rir_seconds, max_queue, lease_seconds, max_attempts, max_concurrent_uploads, upload_stall_seconds, upload_timeout_seconds, min_free_bytes, job_ttl_seconds]
      properties:
        max_upload_bytes: { type: integer, description: 'AVRECON_MAX_UPLOAD_BYTES / --max-upload-bytes' }
        max_part_bytes: { type: integer, description: 'AVRECON_MAX_PART_BYTES' }
        max_manifest_bytes: { type: integer, description: 'AVRECON_MAX_MANIFEST_BYTES' }
        max_parts: { type: integer, description: 'AVRECON_MAX_PARTS' }
        max_image_pixels: { type: integer, description: 'AVRECON_MAX_IMAGE_PIXELS' }
        max_channels: { type: integer, description: 'AVRECON_MAX_CHANNELS' }
        max_rir_seconds: { type: number, description: 'AVRECON_MAX_RIR_SECONDS' }
        max_queue: { type: integer, description: 'AVRECON_MAX_QUEUE' }
        lease_seconds: { type: integer, description: 'AVRECON_LEASE_SECONDS' }
        max_attempts: { type: integer, description: 'AVRECON_MAX_ATTEMPTS' }
        max_concurrent_uploads: { type: integer, description: 'AVRECON_MAX_CONCURRENT_UPLOADS: uploads received at once; more answer 429.' }
        upload_stall_seconds: { type: integer, description: 'AVRECON_UPLOAD_STALL_SECONDS: an upload silent this long answers 408.' }
        upload_timeout_seconds: { type: integer, description: 'AVRECON_UPLOAD_TIMEOUT_SECONDS: the longest an upload may take.' }
        min_free_bytes: { type: integer, description: 'AVRECON_MIN_FREE_BYTES: below this much free disk, new jobs answer 507.' }
        job_ttl_seconds: { type: integer, description: 'AVRECON_JOB_TTL_SECONDS: finished jobs are deleted this long after they finish (0 = never).' }
    Info:
      type: object
      additionalProperties: false
      required: [service, version, kinds, addr, data_dir, database, workers, busy_workers, cluster, queue_depth, jobs, database_bytes, limits]
      properties:
        service: { type: string, const: avrecon }
        version: { type: string }
        kinds: { type: array, items: { type: string }, description: Job kinds this build runs. }
        addr: { type: string }
        data_dir: { type: string }
        database:
          type: string
          description: Where jobs live (`sqlite://…` or `postgres://…`), with any password shown as `***`.
        workers: { type: integer, description: Worker threads of the node that answered (0 for an API node only). }
        busy_workers: { type: integer, description: Of those, running a job now. }
        cluster:
          type: object
          additionalProperties: false
          description: >-
            Every process on this database whose heartbeat (every 5 s) is younger than 15 s: API
            nodes and `avrecon worker` processes. One process on SQLite counts itself.
          required: [nodes_alive, api_nodes_alive, workers_alive, workers_busy]
          properties:
            nodes_alive: { type: integer }
            api_nodes_alive: { type: integer }
            workers_alive: { type: integer, description: Worker threads of the live processes. }
            workers_busy: { type: integer }
        queue_depth: { type: integer, description: Jobs queued in the database (all nodes). }
        jobs:
          type: object
          additionalProperties: { type: integer }
          description: Jobs per status in the database (all nodes).
        database_bytes: { type: integer }
        limits: { $ref: '#/components/schemas/Limits' }
    Health:
      type: object
      additionalProperties: false
      required: [status]
      properties:
        status: { type: string }
    Vec3:
      type: array
      items: { type: number }
      minItems: 3
      maxItems: 3
    Rotation:
      type: object
      additionalProperties: false
      description: Exactly one of the two. `ypr_deg` means R = Rz(yaw)·Rx(pitch)·Ry(roll).
      properties:
        quaternion_wxyz: { type: array, items: { type: number }, minItems: 4, maxItems: 4 }
        ypr_deg: { $ref: '#/components/schemas/Vec3' }
    Pose:
      type: object
      additionalProperties: false
      description: world_from_sensor.
      required: [position_m, rotation]
      properties:
        position_m: { $ref: '#/components/schemas/Vec3' }
        rotation: { $ref: '#/components/schemas/Rotation' }
    TruthBox:
      type: object
      additionalProperties: false
      required: [min_m, max_m]
      properties:
        min_m: { $ref: '#/components/schemas/Vec3' }
        max_m: { $ref: '#/components/schemas/Vec3' }
        label: { type: [string, 'null'] }
        material: { type: [string, 'null'] }
    Truth:
      type: object
      additionalProperties: false
      description: Ground truth in the shape of a synthetic scene's truth.json; when given, the result has an evaluation block.
      properties:
        room: { oneOf: [ { type: 'null' }, { $ref: '#/components/schemas/TruthBox' } ] }
        boxes: { type: array, items: { $ref: '#/components/schemas/TruthBox' } }
        array_centre_m: { oneOf: [ { type: 'null' }, { $ref: '#/components/schemas/Vec3' } ] }
        source_m: { oneOf: [ { type: 'null' }, { $ref: '#/components/schemas/Vec3' } ] }
        points_m: { type: array, items: { $ref: '#/components/schemas/Vec3' } }
        edges: { type: array, items: { type: array, items: { type: integer }, minItems: 2, maxItems: 2 } }
        objects:
          type: array
          description: Which points belong to which scene object.
          items:
            type: object
            additionalProperties: false
            required: [object, type, points]
            properties:
              object: { type: integer }
              type: { type: string }
              points: { type: array, items: { type: integer } }
        views:
          type: array
          description: Where each truth point projects in each view (row, col, range_m, azimuth_deg, elevation_deg, in_fan, and visible, i.e. no surface between the sensor and the point, true when absent).
          items: { type: object }
    RoomManifest:
      type: object
      additionalProperties: false
      required: [kind]
      description: A room job needs `vision`, `audio`, or both. Unknown fields are refused by name.
      properties:
        kind: { const: room }
        name: { type: [string, 'null'], maxLength: 1000 }
        vision:
          type: object
          additionalProperties: false
          required: [baseline_m]
          properties:
            baseline_m: { type: number, exclusiveMinimum: 0, description: Vertical distance from the top to the bottom camera. }
        audio:
          type: object
          additionalProperties: false
          required: [array]
          properties:
            array:
              type: object
              additionalProperties: false
              description: 'Exactly one: `preset` (`dual-circle-48`: 24 mics at r = 0.085 m, 24 at r = 0.106 m offset π/24, inner first) or `positions_m`, in the array frame (about the array centre; default) or, with `frame: room`, in the room frame like `source_position_m` (then `array_position_m`, `array_pixel` and `array_rotation` are refused, and an audio-only result is in that frame). The layout chooses the method: microphones all within 0.5 m of each other are a compact array (the beamformer); wider layouts are microphones spread over the room, located by echo labelling (each channel''s echoes, the image sources their times agree on by multilateration, after Dokmanić et al. 2013), which needs microphones at 4 or more places 0.25 m apart and the loudspeaker at least 0.3 m from every microphone.'
              properties:
                preset: { type: string, enum: [dual-circle-48] }
                positions_m: { type: array, items: { $ref: '#/components/schemas/Vec3' } }
                frame: { type: string, enum: [array, room], default: array, description: 'The frame of positions_m.' }
            array_position_m: { $ref: '#/components/schemas/Vec3' }
            array_pixel: { type: array, items: { type: number }, minItems: 2, maxItems: 2, description: '[u, v] of the top image; the 3D position comes from the depth map.' }
            array_rotation:
              allOf: [ { $ref: '#/components/schemas/Rotation' } ]
              description: 'room_from_array. Audio-only jobs: the room axes are the array''s turned by it (source_position_m is read in them); a planar array may only be turned about its normal (yaw).'
            array_height_m: { type: number, description: 'Height above the floor; resolves a planar array''s up/down ambiguity in audio-only jobs.' }
            source_position_m: { $ref: '#/components/schemas/Vec3' }
            source_pixel: { type: array, items: { type: number }, minItems: 2, maxItems: 2 }
            speed_of_sound_mps: { type: number, description: 'Default 343; or give temperature_c.' }
            temperature_c: { type: number, description: 'c = 331.3·sqrt(1 + T/273.15)' }
            time_zero: { type: string, enum: [emission, direct_path], default: direct_path }
            sweep_band_hz:
              type: array
              items: { type: number }
              minItems: 2
              maxItems: 2
              description: 'Start and end frequency of the exponential sweep of a recording + sweep upload; the RIRs are then computed with Farina''s inverse filter (without it: regularised spectral division, for any excitation).'
        truth: { oneOf: [ { type: 'null' }, { $ref: '#/components/schemas/Truth' } ] }
        options:
          type: object
          additionalProperties: false
          properties:
            audio_window_ms: { type: number, minimum: 5, maximum: 500, description: 'Audio: the part of the response after the direct sound that is analysed, fixed. Absent (the default), the window follows the response: as long as its echoes stand within 30 dB of the direct sound, from 25 ms to 80 ms (a 12 m room''s far walls); a response must hold at least 25 ms after the direct sound. Set it for a hall over 12 m: the fixed window is then taken to hold the room''s first-order echoes (a wall found late in it needs no multiple to confirm it).' }
            min_amplitude: { type: number, exclusiveMinimum: 0, maximum: 1, default: 0.5, description: 'Audio: normalised amplitude below which a reflection is dropped.' }
    SonarManifest:
      type: object
      additionalProperties: false
      required: [kind, views]
      properties:
        kind: { const: sonar }
        name: { type: [string, 'null'], maxLength: 1000 }
        sensor:
          type: object
          additionalProperties: false
          description: 'Required for polar image frames; for .aris recordings the range window, beams and aperture come from the file. Column j of N beams has azimuth −fov/2 + j·fov/(N−1) unless beam_azimuths_deg lists one per column.'
          properties:
            range_min_m: { type: number, minimum: 0 }
            range_max_m: { type: number }
            azimuth_fov_deg: { type: number, exclusiveMinimum: 0, exclusiveMaximum: 180 }
            elevation_fov_deg: { type: number, exclusiveMinimum: 0, exclusiveMaximum: 90 }
            beam_azimuths_deg: { type: [array, 'null'], items: { type: number } }
        views:
          type: array
          minItems: 2
          items:
            type: object
            additionalProperties: false
            required: [frame, pose]
            properties:
              frame: { type: integer, minimum: 0, description: Index of the frame part. }
              aris_frame_index: { type: integer, minimum: 0, description: 'For an .aris part: which ping.' }
              pose: { $ref: '#/components/schemas/Pose' }
        truth: { oneOf: [ { type: 'null' }, { $ref: '#/components/schemas/Truth' } ] }
        options:
          type: object
          additionalProperties: false
          properties:
            sigma_m: { type: number, exclusiveMinimum: 0, maximum: 1, description: 'Association threshold σ, metres: how far apart the elevation arcs of one point seen from two views may pass (paper §IV.B). Default: 2 resolution cells sqrt(Δr² + (r·Δθ)²) of the feature (about 12 mm at 1.35 m for an ARIS Explorer 3000), right for poses known to a few millimetres; poses known less well need more, at the risk of pairing features of different points.' }
    RoomResult:
      type: object
      description: |
        SPEC §4 room result; all coordinates in the room frame. In an audio-only job the room
        frame is the array frame (origin `array_centre`, identity rotation). With vision the
        origin is the top camera (`top_camera`, z up, +y the wall axis nearest the top camera's
        forward direction) and `room_from_camera_rotation` is the top camera's alignment; a
        combined job fuses the two halves' boundaries (see `fusion`; audio offsets where both
        agree, glass and mirrors from their disagreement, vision geometry seen behind a boundary
        dropped) and reports the vision planes and cuboids with the audio reflectors moved into
        that frame. Vision `elements` rows list the planes (type 1) then the
        cuboids (type 2); label index table 0 unknown, 1 wall, 2 floor, 3 ceiling, 4 object,
        5 table, 6 cabinet, 7 shelf, 8 sofa. Vision confidences are the valid-disparity fraction
        of the pixels that see the face (featureless, glass and mirror faces score low). A boundary nothing
        measured has `offset_m` null and a `reason` in `room.boundaries`, and is null in the matching
        coordinates of `room.min_m`, `max_m`, `size_m`. `elements` rows are `[type, x_min, x_max, y_min, y_max,
        z_min, z_max, label, materials]` (type 1 plane, 2 cuboid; label index 0 = unknown;
        material mask bits wood, painted, paper, glass, brick, metal, flat, plastic, textured,
        glossy, shiny from bit 0), one per plane in the order of `planes`.
      additionalProperties: false
      required: [schema_version, frame, room, planes, cuboids, reflectors, elements, sensors, evaluation, timings_ms]
      properties:
        schema_version: { type: integer, const: 2, description: 'The shape of this result: 2 since `room.boundaries` is a list with a `side` per entry (results without the field keyed the boundaries by side).' }
        frame:
          type: object
          additionalProperties: false
          required: [origin]
          properties:
            origin: { type: string, enum: [array_centre, top_camera, manifest], description: 'manifest: an audio-only job whose microphones were given in the room frame (array.frame room); the result is in that frame and sensors.array_centre_m is their centroid.' }
            room_from_array_rotation: { $ref: '#/components/schemas/Matrix3' }
            room_from_camera_rotation: { $ref: '#/components/schemas/Matrix3' }
        room:
          type: object
          additionalProperties: false
          required: [min_m, max_m, size_m, boundaries]
          properties:
            min_m: { $ref: '#/components/schemas/PartialVec3' }
            max_m: { $ref: '#/components/schemas/PartialVec3' }
            size_m: { $ref: '#/components/schemas/PartialVec3' }
            boundaries:
              type: array
              description: 'The six sides, each once, in the order -x, +x, -y, +y, -z, +z; a side nothing measured has offset_m null and a reason, and its coordinate is null in min_m, max_m and size_m.'
              maxItems: 6
              items: { $ref: '#/components/schemas/RoomBoundary' }
        planes:
          type: array
          items:
            type: object
            additionalProperties: false
            required: [id, axis, offset_m, normal, bounds_min_m, bounds_max_m, role, label, materials, sources, confidence]
            properties:
              id: { type: integer, minimum: 0 }
              axis: { type: string, enum: [x, y, z], description: 'The axis nearest the normal.' }
              offset_m: { type: number, description: 'normal · p = offset_m on the plane.' }
              normal: { $ref: '#/components/schemas/Vec3' }
              bounds_min_m: { $ref: '#/components/schemas/Vec3' }
              bounds_max_m: { $ref: '#/components/schemas/Vec3' }
              role: { type: string, enum: [boundary, object] }
              boundary: { oneOf: [ { type: 'null' }, { $ref: '#/components/schemas/Side' } ], description: 'The room side this plane bounds (null for an object plane).' }
              reflector: { type: [integer, 'null'], description: 'Index into reflectors (the first, in a combined job); null for a floor placed from array_height_m or a plane only vision found.' }
              reflectors: { type: array, items: { type: integer, minimum: 0 }, description: 'Vision and combined jobs: every reflector whose reflection point became part of this plane.' }
              label: { type: [string, 'null'] }
              materials: { type: array, items: { type: string } }
              sources: { type: array, items: { type: string, enum: [audio, vision] } }
              placed_from: { type: string, enum: [array_height_m], description: 'Audio: a floor no reflector measured, placed from the manifest (sources is then empty).' }
              confidence: { type: number, minimum: 0, maximum: 1 }
              inliers: { type: integer, minimum: 0, description: 'Vision: points the plane was fitted to.' }
              rms_m: { type: number, minimum: 0, description: 'Vision: RMS distance of those points from the plane.' }
        cuboids:
          type: array
          items:
            type: object
            required: [id, min_m, max_m, label, materials, sources]
            properties:
              id: { type: integer, minimum: 0 }
              min_m: { $ref: '#/components/schemas/Vec3' }
              max_m: { $ref: '#/components/schemas/Vec3' }
              label: { type: [string, 'null'] }
              materials: { type: array, items: { type: string } }
              sources: { type: array, items: { type: string } }
              confidence: { type: number, minimum: 0, maximum: 1 }
              planes: { type: array, items: { type: integer, minimum: 0 }, description: Ids of the planes it was extruded from. }
        vision:
          type: object
          description: Vision jobs only, diagnostics of the stereo half.
          additionalProperties: false
          required: [valid_disparity_fraction, reliable_range_m, quarter_turns, pair_rotation_deg, shared_rotation, align_inliers, align_rms_deg, seen_through]
          properties:
            valid_disparity_fraction: { type: number, minimum: 0, maximum: 1 }
            reliable_range_m: { type: number, exclusiveMinimum: 0, description: 'The farthest range the pair measures reliably, for a ray at right angles to the baseline (nearer toward the poles, with the sine of the angle to the baseline): a range whose noise would exceed a tenth of it (a disparity under 2.5 rows at the matcher''s 0.25-row noise) is not a measurement, and no plane, boundary or cuboid is built from it.' }
            quarter_turns: { type: integer, minimum: 0, maximum: 3 }
            pair_rotation_deg: { type: number, minimum: 0, description: Angle between the two images' own alignments. }
            shared_rotation: { type: boolean, description: 'Both images were resampled with one rotation fitted to their lines together (it explained each image at least 90 % as well as its own alignment and needed no quarter turn between the pictures); false: each image with its own.' }
            align_inliers: { type: array, items: { type: integer, minimum: 0 } }
            align_rms_deg: { type: array, items: { type: number, minimum: 0 } }
            seen_through:
              type: array
              description: 'Room sides whose bounding plane vision sees through a nearer parallel plane (a window or a mirror in a wall, the paper''s failure modes): the side keeps what vision measured (seen_m) with its confidence cut to a quarter and the material the geometry suggests (glass; glossy + shiny when the far plane is where the opposite wall''s mirror image in the nearer plane would be).'
              items:
                type: object
                additionalProperties: false
                required: [side, through_m, seen_m, kind]
                properties:
                  side: { $ref: '#/components/schemas/Side' }
                  through_m: { type: number, description: The nearer plane's offset. }
                  seen_m: { type: number, description: The far plane's offset (the side's). }
                  kind: { type: string, enum: [glass, mirror] }
        fusion:
          description: 'Combined jobs: per room side how the audio and vision boundaries related (agree, mirror, glass, audio_object, disagree, audio_hidden, vision_nearer, audio_only, vision_only, neither), each offset, the fused one; the vision planes and cuboids dropped as seen behind a boundary; and what became of each accepted reflection point (projected onto the segmentation: a plane over its segment when the segment''s points fit a plane within 0.3 rad of the reflector''s axis, else a 50 cm square at the point; then merged with vision''s planes). null otherwise.'
          oneOf:
            - type: 'null'
            - type: object
              additionalProperties: false
              required: [sides, dropped_behind_boundaries, reflection_points]
              properties:
                dropped_behind_boundaries: { type: integer, minimum: 0 }
                reflection_points:
                  type: array
                  items:
                    type: object
                    additionalProperties: false
                    required: [reflector, point_m, segment, extent, plane]
                    properties:
                      reflector: { type: integer, minimum: 0, description: Index into reflectors. }
                      point_m: { $ref: '#/components/schemas/Vec3' }
                      segment: { type: [integer, 'null'], minimum: 0, description: 'Label of the segment the point projects onto.' }
                      extent: { type: string, enum: [segment, patch, none], description: 'segment: the plane spans the segment; patch: a 50 cm square; none: the reflector is more than 0.3 rad from every axis and builds no plane.' }
                      plane: { type: [integer, 'null'], minimum: 0, description: 'Id of the plane it ended in (null when none, or dropped).' }
                sides:
                  type: object
                  additionalProperties:
                    type: object
                    additionalProperties: false
                    required: [outcome, audio_m, vision_m, fused_m, sources, materials]
                    properties:
                      outcome: { type: string, enum: [agree, mirror, glass, audio_object, disagree, audio_hidden, vision_nearer, audio_only, vision_only, neither] }
                      audio_m: { type: [number, 'null'], description: 'null when no reflector measured the side (a floor placed from array_height_m included).' }
                      vision_m: { type: [number, 'null'], description: 'null when no plane bounded the side.' }
                      fused_m: { type: number }
                      sources: { type: array, items: { type: string, enum: [audio, vision] } }
                      materials: { type: array, items: { type: string }, description: Materials the disagreement adds. }
        reflectors:
          type: array
          description: Every picked reflection in order of arrival; rejected ones build no geometry.
          items:
            type: object
            additionalProperties: false
            required: [toa_s, azimuth_deg, elevation_deg, amplitude, image_source_m, point_m, plane, accepted, reason]
            properties:
              toa_s: { type: number, description: Time of arrival from the emission. }
              azimuth_deg: { type: number }
              elevation_deg: { type: number }
              amplitude: { type: number, minimum: 0, description: Level relative to the direct sound, spreading compensated. }
              image_source_m: { $ref: '#/components/schemas/Vec3' }
              point_m: { oneOf: [ { type: 'null' }, { $ref: '#/components/schemas/Vec3' } ] }
              plane:
                type: object
                additionalProperties: false
                required: [normal, offset_m]
                properties:
                  normal: { $ref: '#/components/schemas/Vec3' }
                  offset_m: { type: number }
              accepted: { type: boolean }
              reason: { oneOf: [ { type: 'null' }, { type: string, enum: [second_order, third_order, higher_order, behind_array, degenerate, beyond_boundary] } ], description: 'Why a reflector was rejected (null when accepted): second_order / third_order / higher_order (fourth or more), a multiple of the accepted planes or of the walls the room fit chose; behind_array; degenerate; beyond_boundary, read as a plane beyond the room''s wall on its axis that no image of the walls explains.' }
        elements:
          type: array
          items: { type: array, items: { type: number } }
        audio:
          type: object
          additionalProperties: false
          required: [method]
          description: 'Jobs with audio: how the image sources were found, chosen from the microphones'' layout.'
          properties:
            method: { type: string, enum: [beamformer, echo_labelling], description: 'beamformer: a compact array''s direction–time map; echo_labelling: microphones spread over the room, each one''s echoes labelled by multilateration (artifacts echoes.json and labelled_echoes.json).' }
        sensors:
          type: object
          additionalProperties: false
          required: [array_centre_m, source_m, top_camera_m, bottom_camera_m]
          properties:
            array_centre_m: { oneOf: [ { type: 'null' }, { $ref: '#/components/schemas/Vec3' } ] }
            source_m: { oneOf: [ { type: 'null' }, { $ref: '#/components/schemas/Vec3' } ] }
            top_camera_m: { oneOf: [ { type: 'null' }, { $ref: '#/components/schemas/Vec3' } ] }
            bottom_camera_m: { oneOf: [ { type: 'null' }, { $ref: '#/components/schemas/Vec3' } ] }
        evaluation:
          oneOf:
            - type: 'null'
            - type: object
              description: Present when the manifest's truth has a room.
              additionalProperties: false
              required: [boundaries, found, max_error_m, size_error_m]
              properties:
                boundaries:
                  type: object
                  additionalProperties:
                    type: object
                    additionalProperties: false
                    required: [truth_m, estimate_m, error_m]
                    properties:
                      truth_m: { type: number }
                      estimate_m: { type: [number, 'null'] }
                      error_m: { type: [number, 'null'], minimum: 0 }
                      distance_m: { type: number, minimum: 0, description: 'Vision: distance of the true boundary from the top camera.' }
                      relative_error: { type: number, minimum: 0 }
                found: { type: integer, minimum: 0, maximum: 6, description: Boundaries found (audio) or bounded by a plane (vision). }
                max_error_m: { type: [number, 'null'] }
                size_error_m: { $ref: '#/components/schemas/PartialVec3' }
                size_relative_error: { $ref: '#/components/schemas/PartialVec3' }
                table:
                  description: 'Combined jobs: laid out like Table 3 of the audio-visual paper. Per boundary a row for what sound measured (row audio, source A), what vision measured (row vision, source V) and the fused value (row fused, source the halves behind it: A, V or A+V), then one row per face of each truth box that does not lie on a room boundary (object `sofa 0 +x`: box 0''s +x face), (row object) with the face of the cuboid overlapping it most (IoU ≥ 0.1) and that cuboid''s sources (`none` and null estimate when no cuboid overlaps the box).'
                  oneOf:
                    - type: 'null'
                    - type: array
                      items:
                        type: object
                        additionalProperties: false
                        required: [object, source, truth_m, estimate_m, error_m]
                        properties:
                          object: { type: string }
                          axis: { type: string, enum: [x, y, z] }
                          row: { type: string, enum: [audio, vision, fused, object] }
                          source: { type: string, enum: [A, V, A+V, none] }
                          truth_m: { type: number }
                          estimate_m: { type: [number, 'null'] }
                          error_m: { type: [number, 'null'], minimum: 0 }
                reflectors:
                  type: array
                  description: 'Audio: each accepted reflector matched to the true surface (room side, or box:K:side) whose first-order image of the loudspeaker lies nearest its image source.'
                  items:
                    type: object
                    additionalProperties: false
                    required: [reflector, surface, image_error_m, azimuth_error_deg, elevation_error_deg]
                    properties:
                      reflector: { type: integer, minimum: 0, description: Index into reflectors. }
                      surface: { type: [string, 'null'], description: 'null for a phantom: no true first-order image within 0.10 m.' }
                      image_error_m: { type: number, minimum: 0 }
                      azimuth_error_deg: { type: number }
                      elevation_error_deg: { type: number }
                phantoms: { type: integer, minimum: 0, description: 'Audio: accepted reflectors no true surface explains.' }
                max_azimuth_error_deg: { type: [number, 'null'], description: 'Audio: largest azimuth error of matched reflectors within 60° of the horizon.' }
                cuboids:
                  type: array
                  description: 'Vision: per truth box, the cuboid overlapping it most.'
                  items:
                    type: object
                    additionalProperties: false
                    required: [truth_min_m, truth_max_m, label, material, cuboid, iou, max_face_error_m]
                    properties:
                      truth_min_m: { $ref: '#/components/schemas/Vec3' }
                      truth_max_m: { $ref: '#/components/schemas/Vec3' }
                      label: { type: [string, 'null'] }
                      material: { type: [string, 'null'] }
                      cuboid: { type: [integer, 'null'] }
                      iou: { type: number, minimum: 0, maximum: 1 }
                      max_face_error_m: { type: [number, 'null'], minimum: 0 }
        timings_ms: { $ref: '#/components/schemas/Timings' }
    RoomBoundary:
      type: object
      additionalProperties: false
      required: [side, offset_m, sources, materials, confidence]
      properties:
        side: { $ref: '#/components/schemas/Side' }
        offset_m: { type: [number, 'null'], description: 'Coordinate of the plane on its axis; null when nothing measured the side (vision: no plane within the reliable range bounds it, see `reason`; the model still draws a wall there to close the room, at its `extras.drawn_at_m`).' }
        reason: { type: string, enum: [no-wall-plane, no-plane, up-down-unknown, no-echo], description: 'Why offset_m is null. Vision: no-wall-plane, no plane within the reliable range (`vision.reliable_range_m`) bounds the wall (featureless, white, glass, open), though the floor and ceiling run toward it; no-plane, nothing measured the side. Fused: up-down-unknown, the floor or ceiling vision did not measure, heard by a planar array with nothing to tell up from down (no `array_height_m`, no floor seen): its echoes fit the floor and ceiling swapped as well. Audio only: no-echo, no accepted first-order echo placed this side (absorbent, shadowed, or later than the analysis window).' }
        sources: { type: array, items: { type: string, enum: [audio, vision] } }
        placed_from: { type: string, enum: [array_height_m], description: 'Audio: a floor no reflector measured, placed from the manifest (sources is then empty).' }
        echo_order: { type: integer, enum: [2, 3], description: 'Audio-only jobs: the side was placed from a multiple of this order between it and the opposite side (its own first-order echo came within the direct sound); absent when its own echo placed it.' }
        materials: { type: array, items: { type: string } }
        confidence: { type: number, minimum: 0, maximum: 1 }
    Side:
      type: string
      description: 'A side of the room box, named by its outward normal: -x, +x, -y, +y, -z (the floor), +z (the ceiling).'
      enum: ['-x', '+x', '-y', '+y', '-z', '+z']
    PartialVec3:
      type: array
      minItems: 3
      maxItems: 3
      items: { type: [number, 'null'] }
    Matrix3:
      type: array
      minItems: 3
      maxItems: 3
      items: { $ref: '#/components/schemas/Vec3' }
    SonarResult:
      type: object
      description: SPEC §4 sonar result; positions in the world frame of the view poses.
      additionalProperties: false
      required: [views, features, correspondences, points, evaluation, timings_ms]
      properties:
        views:
          type: array
          description: One entry per view, in manifest order, whether or not anything was found in it.
          items:
            type: object
            additionalProperties: false
            required: [view, features, roi_fraction, roi_threshold, no_feature_reason]
            properties:
              view: { type: integer, minimum: 0 }
              features: { type: integer, minimum: 0, description: Features found in this view. }
              roi_fraction: { type: number, description: Share of the frame's pixels inside the region of interest. }
              roi_threshold: { type: number, description: "Intensity that defined the region of interest (smoothed image): the median over the range rows of each row's threshold." }
              no_feature_reason:
                type: [string, 'null']
                description: >-
                  Null when the view has features; else why not, a code and a sentence:
                  `no-region` (nothing stands out of the background), `region-is-speckle` (the
                  region of interest grew over most of the fan: no target brighter than the
                  background), `no-corner` (a region, but no corner on its outline).
        features:
          type: array
          items:
            type: object
            additionalProperties: false
            required: [view, id, row, col, range_m, azimuth_deg]
            properties:
              view: { type: integer, minimum: 0 }
              id: { type: integer, minimum: 0, description: Index among the view's features. }
              row: { type: number, description: Sub-pixel row (range bin). }
              col: { type: number, description: Sub-pixel column (beam). }
              range_m: { type: number }
              azimuth_deg: { type: number }
        correspondences:
          type: array
          items:
            type: object
            additionalProperties: false
            required: [views]
            properties:
              views:
                type: array
                description: '[view, feature id] pairs seeing the same 3D point; a feature is used at most once.'
                items: { type: array, items: { type: integer }, minItems: 2, maxItems: 2 }
        points:
          type: array
          description: One per correspondence, same order.
          items:
            type: object
            additionalProperties: false
            required: [position_m, views, elevations_deg, residual_m]
            properties:
              position_m: { $ref: '#/components/schemas/Vec3' }
              views: { type: array, items: { type: integer } }
              elevations_deg: { type: array, items: { type: number }, description: The elevation the point implies in each of its views. }
              residual_m: { type: number, minimum: 0, description: RMS of the range and azimuth residuals over its views, metres. }
              initial_m: { $ref: '#/components/schemas/Vec3' }
              arc_distance_m: { type: number, description: Closest approach of the elevation arcs (paper eq. 6–7), the starting value. }
        evaluation:
          oneOf:
            - { type: 'null' }
            - $ref: '#/components/schemas/SonarEvaluation'
        timings_ms: { $ref: '#/components/schemas/Timings' }
    SonarEvaluation:
      type: object
      additionalProperties: false
      description: With truth points, each matched to its nearest estimate within 30 mm (closest pairs first, each used once); a truth point with none that close is missed (point, estimate_m and error_m null), and an estimate matched to no truth point is extra.
      required: [points, rmse_m, matched, missed, extra]
      properties:
        points:
          type: array
          items:
            type: object
            additionalProperties: false
            required: [truth, truth_m, point, estimate_m, error_m]
            properties:
              truth: { type: integer }
              truth_m: { $ref: '#/components/schemas/Vec3' }
              point: { type: [integer, 'null'] }
              estimate_m: { oneOf: [ { type: 'null' }, { $ref: '#/components/schemas/Vec3' } ] }
              error_m: { type: [number, 'null'] }
        rmse_m: { type: [number, 'null'] }
        matched: { type: integer }
        missed: { type: integer }
        extra: { type: integer }
    Timings:
      type: object
      description: Milliseconds per stage.
      additionalProperties: { type: integer, minimum: 0 }
