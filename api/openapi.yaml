openapi: 3.1.0
info:
  title: quadtune tuning service
  version: 0.1.0
  summary: Queue quadcopter gain-tuning jobs durably and fetch the tuned tables.
  description: |
    `quadtune serve` runs tuning jobs in the order they were submitted, at most
    `--jobs` at once, and keeps every acknowledged job in an embedded SQLite
    database under the data directory, or in PostgreSQL (`--store`).

    **Roles.** Several processes may share one store: `quadtune serve --jobs 0`
    is an API-only node (it answers every operation here and runs no job), and
    `quadtune worker` processes run the jobs and serve no HTTP. Every API node
    answers for every job: its status and progress are read from the store, a
    cancel reaches the job's worker at its next heartbeat, and the event stream
    of a job another process runs follows the store (PostgreSQL announces each
    change with NOTIFY). A finished job's files (result, history, exports,
    plots) are in the store too, so the nodes share no filesystem.

    **Durability.** A `202` from `POST /v1/jobs` means the job is committed to
    disk. If the server (or the worker running a job) is killed, every queued
    job is still queued when it starts again, and a job that was running is
    queued again at its original place once its lease expires (at once when
    the process restarts on the same host) and **resumes from its last
    checkpoint**, taken between generations (CMA-ES, lq-CMA-ES, DE and
    random search on one cost; the other optimisers and trade-off jobs run again from the
    start). Either way the result is byte for byte that of an uninterrupted
    run: the engine is deterministic for a given request and seed. SIGTERM re-queues the running job the same way and exits
    within a few seconds.

    **Errors.** Every error is a JSON body `{"error": {"code", "message",
    "field"}}`. Malformed JSON is `400`; a well-formed body of the wrong shape
    (types, unknown or missing fields; a key given twice in an object or a
    number out of a double's range, anywhere in the body, an inline
    objective included, is `invalid_request` with its path), a value the engine rejects (unknown
    objective or optimiser; `invalid_objective` for any objective it refuses,
    inverted bounds included) or a value over a limit is `422`; bodies over
    1 MiB are `413`; a full queue is `429` (at most `--max-queue` jobs,
    default 1000, wait; running jobs do not count); a missing or wrong token
    is `401`.

    **Limits.** Budget at most 100 000 evaluations; one evaluation at most
    600 simulated seconds and 16 scenarios (flights, counting every draw);
    budget × flights per evaluation at most `serve --max-flights` (default
    200 000; `422` `too_many_flights`, field `budget`, the message naming
    `objective.scenarios`); request bodies at most 1 MiB.

    **Objectives inline** take every field of an objective file: scenario
    entries declared from parts, distributions with `draws`, `seed`,
    `combine` (`mean`, `max`, `cvar` with `alpha`), `normalise`,
    `constraints`, tied space entries (`tie`), `validation`. Errors name the
    field inside the objective (`objective.scenarios[0].draws`). A finished
    job's result holds `validation` (`passed`, `start`, `tuned` with `mean`,
    `p90`, `worst`, `diverged`; `flights`, `set`; and `rejected`, each with
    `evaluation`, `cost`, `tuned`, when the optimiser's best failed and the
    run validated its earlier incumbents, offering the first that passed).

    **Slow clients.** A request's line and headers must arrive within 10 s
    of the connection (or of the previous answer on a keep-alive
    connection), else the connection is closed without an answer; a JSON
    body must arrive whole within 5 s of the headers, else `408` and the
    connection is closed. A request head that is not valid HTTP/1.1 (the
    request line, a header, `Content-Length`) is `400` `malformed_request`;
    more than 100 headers, or a head (request line and headers) over 64 KiB
    (checked between reads, so up to 128 KiB may pass), is `431`
    `request_head_too_large`; a URL (path and query) over 8 KiB is `414`
    `uri_too_long`. These answers too carry the error body, and the first
    two close the connection.

    **Authentication.** When the server has a token (`--token-file` or
    `QUADTUNE_TOKEN`), every endpoint but `/healthz` and the dashboard
    (`/`, `/dashboard/{name}`: a page and its files, which hold no data)
    needs `Authorization: Bearer <token>`.
  license:
    name: MIT OR Apache-2.0
servers:
  - url: http://127.0.0.1:8080
security:
  - bearer: []
tags:
  - name: jobs
  - name: objectives
  - name: operations
  - name: dashboard

paths:
  /v1/jobs:
    post:
      operationId: submitJob
      tags: [jobs]
      summary: Submit a tuning job.
      description: |
        Resolves the objective (a name from `GET /v1/objectives`, or an inline
        objective) and queues the job. With an `Idempotency-Key`, a retried
        submission with the same request returns the same job (and
        `Idempotent-Replayed: true`); the same key with a different request is
        `409`.
      parameters:
        - $ref: '#/components/parameters/IdempotencyKey'
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/JobSubmission'
            examples:
              named:
                value: {objective: paper, optimizer: cmaes, budget: 2000, seed: 1}
      responses:
        '202':
          description: Queued (or, with a reused Idempotency-Key, the job created then).
          headers:
            Location:
              description: The job's URL, `/v1/jobs/{id}`.
              schema: {type: string}
            Idempotency-Key:
              description: The key given, echoed.
              schema: {type: string}
            Idempotent-Replayed:
              description: '`true` when the key named an existing job.'
              schema: {type: string}
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Job'}
        '400': {$ref: '#/components/responses/BadRequest'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '408': {$ref: '#/components/responses/RequestTimeout'}
        '409': {$ref: '#/components/responses/Conflict'}
        '413': {$ref: '#/components/responses/PayloadTooLarge'}
        '415': {$ref: '#/components/responses/UnsupportedMediaType'}
        '422': {$ref: '#/components/responses/Unprocessable'}
        '429': {$ref: '#/components/responses/TooManyRequests'}
    get:
      operationId: listJobs
      tags: [jobs]
      summary: List jobs, newest first.
      parameters:
        - name: status
          in: query
          description: Only jobs in this status; anything else (empty included) is `400 invalid_status`.
          schema: {$ref: '#/components/schemas/JobStatus'}
        - name: limit
          in: query
          schema: {type: integer, minimum: 1, maximum: 100, default: 20}
        - name: cursor
          in: query
          description: |
            The `next_cursor` of the previous page: a positive whole number
            of at most 18 digits. Anything else (empty included) is
            `400 invalid_cursor`.
          schema: {type: string, pattern: '^[1-9][0-9]{0,17}$'}
      responses:
        '200':
          description: One page of jobs.
          content:
            application/json:
              schema:
                type: object
                required: [jobs, next_cursor]
                properties:
                  jobs:
                    type: array
                    items: {$ref: '#/components/schemas/Job'}
                  next_cursor:
                    type: [string, 'null']
                    description: Pass as `cursor` for the next page; null on the last.
        '400': {$ref: '#/components/responses/BadRequest'}
        '401': {$ref: '#/components/responses/Unauthorized'}

  /v1/jobs/{id}:
    get:
      operationId: getJob
      tags: [jobs]
      summary: A job, with its progress, rate and time left.
      parameters:
        - $ref: '#/components/parameters/JobId'
      responses:
        '200':
          description: The job.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Job'}
        '400': {$ref: '#/components/responses/BadRequest'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '404': {$ref: '#/components/responses/NotFound'}
    delete:
      operationId: deleteJob
      tags: [jobs]
      summary: Delete a finished job, its row and its files.
      description: |
        A succeeded, failed or cancelled job is deleted with everything it
        kept (result, history, plots, exports); its Idempotency-Key may be
        used again. Deleting is idempotent in effect: a second DELETE finds
        no job and answers `404` `job_not_found`, as for an id that never
        existed. A queued or running job is `409` `job_not_finished`: cancel
        it first. `serve --retain` and `--max-disk` delete finished jobs the
        same way.
      parameters:
        - $ref: '#/components/parameters/JobId'
      responses:
        '204':
          description: Deleted.
        '400': {$ref: '#/components/responses/BadRequest'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '404': {$ref: '#/components/responses/NotFound'}
        '409': {$ref: '#/components/responses/Conflict'}

  /v1/jobs/{id}/events:
    get:
      operationId: jobEvents
      tags: [jobs]
      summary: Server-sent events of a job, until it ends.
      description: |
        Events: `status` (data: the Job) first and whenever the status
        changes; `progress` (data: Progress with `id`) while it runs; `end`
        (data: the final Job), after which the stream closes. A job that
        already ended gives `status` then `end`. The stream also closes
        (without `end`) when the server shuts down: reconnect.

        Any API node follows any job, wherever it runs: a job of another
        process is re-read from the store when the store announces a change
        (PostgreSQL's LISTEN/NOTIFY; at most 2 s apart in any case), or
        every 250 ms (SQLite, or while PostgreSQL's feed is down).

        Each `progress` event has an `id:` line, `ATTEMPT.EVALUATIONS`: the
        job's attempt and the last evaluation whose cost the stream has
        sent. (On a node that does not run the job, the costs in `recent`
        are those the running process has checkpointed, so they come a
        little behind `evaluations`, and the id says how far they go; those
        after its last checkpoint are in its history once it ends.) A client that reconnects with that id as `Last-Event-ID` (as
        EventSource does by itself) gets, after the first `status` event,
        `progress` events whose `recent` lists the costs of the evaluations
        after it that the store holds (those up to the job's last
        checkpoint; an id of an earlier attempt is answered the same, since
        a job's evaluations are the same in every attempt, and one of a
        later attempt than the job's gets none); then the stream goes on
        as usual. `0.0` (no evaluation, of an attempt no later than any)
        asks for every cost from the first, as the dashboard does when it
        opens a running job. On the node that runs the job, a gap the store
        cannot fill within 5 s (a job that writes no checkpoints:
        nelder-mead, pso, sa, a trade-off run) is left, and the job's live
        costs follow.
      parameters:
        - $ref: '#/components/parameters/JobId'
        - name: Last-Event-ID
          in: header
          required: false
          description: The `id` of the last `progress` event received.
          schema:
            type: string
            pattern: '^[0-9]{1,10}\.[0-9]{1,20}$'
            example: '1.240'
      responses:
        '200':
          description: |
            A `text/event-stream` (the WHATWG server-sent events format):
            events separated by a blank line, each an `event:` line (`status`,
            `progress` or `end`) and a `data:` line holding one JSON object
            (a Job for `status` and `end`, a Progress with `id` for
            `progress`); comment lines (`:`) keep the connection alive.
          content:
            text/event-stream:
              # One event, as a server-sent events parser reads it (what
              # OpenAPI 3.2 calls the item schema of a stream).
              schema:
                type: object
                required: [event, data]
                properties:
                  event: {type: string, enum: [status, progress, end]}
                  id:
                    type: string
                    description: "`progress` events only: ATTEMPT.EVALUATIONS, the value to send back as Last-Event-ID."
                  data:
                    type: string
                    description: One JSON object, on one line (a Job, or a Progress with `id`).
              example: |
                event: status
                data: {"id": "5f0c…", "status": "running", …}

                event: progress
                id: 1.40
                data: {"id": "5f0c…", "status": "running", "progress": {"evaluations": 40, …}}

                event: end
                data: {"id": "5f0c…", "status": "succeeded", …}
        '400': {$ref: '#/components/responses/BadRequest'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '404': {$ref: '#/components/responses/NotFound'}

  /v1/jobs/{id}/cancel:
    post:
      operationId: cancelJob
      tags: [jobs]
      summary: Cancel a job.
      description: |
        A queued job is cancelled at once (`200`). A running job is asked to
        stop (`202`, `cancel_requested: true`) and becomes `cancelled` when
        its engine notices (watch the events). Cancelling a cancelled job is
        `200`; a job that succeeded or failed is `409`.
      parameters:
        - $ref: '#/components/parameters/JobId'
      responses:
        '200':
          description: The job, now cancelled.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Job'}
        '202':
          description: The job, asked to stop.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Job'}
        '400': {$ref: '#/components/responses/BadRequest'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '404': {$ref: '#/components/responses/NotFound'}
        '409': {$ref: '#/components/responses/Conflict'}

  /v1/jobs/{id}/result:
    get:
      operationId: getJobResult
      tags: [jobs]
      summary: The tuned gains, table, and each scenario's metrics before and after.
      parameters:
        - $ref: '#/components/parameters/JobId'
      responses:
        '200':
          description: The result of a succeeded job.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Result'}
        '400': {$ref: '#/components/responses/BadRequest'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '404': {$ref: '#/components/responses/NotFound'}
        '409': {$ref: '#/components/responses/Conflict'}

  /v1/jobs/{id}/export:
    get:
      operationId: exportJob
      tags: [jobs]
      summary: The tuned gains in one of the `quadtune export` formats, as a download.
      parameters:
        - $ref: '#/components/parameters/JobId'
        - name: format
          in: query
          required: true
          description: |
            An export format, spelt as `quadtune export --format` takes it:
            json, toml, yaml, c, rust, matlab, markdown or csv, in any case,
            or a file extension (`h`, `rs`, `m`, `md`, `yml`), ASCII
            whitespace (space, tab, CR, LF, VT, FF) around it ignored. Anything else
            is `400 unknown_format` (an empty value too).
          schema:
            type: string
            pattern: '^[ \t\n\v\f\r]*([jJ][sS][oO][nN]|[tT][oO][mM][lL]|[yY][aA][mM][lL]|[yY][mM][lL]|[cC]|[hH]|[rR][uU][sS][tT]|[rR][sS]|[mM][aA][tT][lL][aA][bB]|[mM]|[mM][aA][rR][kK][dD][oO][wW][nN]|[mM][dD]|[cC][sS][vV])[ \t\n\v\f\r]*$'
        - name: allow_unvalidated
          in: query
          required: false
          description: |
            Gains whose run did not pass its held-out validation are refused
            in the firmware formats (c, rust, matlab) with
            `409 unvalidated_gains` (field `allow_unvalidated`), as
            `quadtune export` refuses them without `--allow-unvalidated`;
            `true` writes them anyway. The data formats are never refused.
          schema: {type: string, enum: ['true', 'false'], default: 'false'}
        - name: pick
          in: query
          required: false
          description: |
            For a job of a trade-off objective (one with `objectives`): export
            this point of its front instead of the knee (which is what the
            export is without `pick`): `knee`, `index:N` (position in
            `GET /v1/jobs/{id}/pareto`'s `points`) or `min:METRIC` (the least
            value of ise_pos, ise_att, tv_att, tv_thr, max_pos, iae_pos or
            iae_att). The point's cost and held-out validation are computed
            again, and its rule and objectives are in the provenance (`pick`).
            A rule that does not match the pattern is `400`; a job without a
            front is `409 no_front`; an index past the front or conditions no
            point satisfies are `422 no_point`, naming the field.
          schema:
            type: string
            pattern: '^(knee|index:[0-9]{1,18}|min:(ise_pos|ise_att|tv_att|tv_thr|max_pos|iae_pos|iae_att))$'
        - name: where
          in: query
          required: false
          description: |
            With `pick=min:METRIC`: only points with `METRIC<=VALUE`; several
            conditions separated by commas (`tv_att<=500,max_pos<=0.2`), no
            spaces; VALUE a decimal number (at most 15 digits either side of
            the point, a two-digit exponent). Not matching the pattern is
            `400`; conditions without `pick=min:METRIC` are
            `422 invalid_parameter` (field `where`).
          schema:
            type: string
            pattern: '^(ise_pos|ise_att|tv_att|tv_thr|max_pos|iae_pos|iae_att)<=-?[0-9]{1,15}(\.[0-9]{1,15})?([eE][+-]?[0-9]{1,2})?(,(ise_pos|ise_att|tv_att|tv_thr|max_pos|iae_pos|iae_att)<=-?[0-9]{1,15}(\.[0-9]{1,15})?([eE][+-]?[0-9]{1,2})?)*$'
      responses:
        '200':
          description: "The export, with its content type and `Content-Disposition: attachment; filename=…`."
          headers:
            Content-Disposition:
              schema: {type: string}
          content:
            # The format's own media type (with `charset=utf-8` on text).
            application/json:
              schema:
                type: object
                description: The gains file with its `provenance` (`format=json`).
            application/toml: {schema: {type: string}}
            application/yaml: {schema: {type: string}}
            text/x-c: {schema: {type: string}}
            text/x-rust: {schema: {type: string}}
            text/x-matlab: {schema: {type: string}}
            text/markdown: {schema: {type: string}}
            text/csv: {schema: {type: string}}
        '400': {$ref: '#/components/responses/BadRequest'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '404': {$ref: '#/components/responses/NotFound'}
        '409': {$ref: '#/components/responses/Conflict'}
        '422': {$ref: '#/components/responses/Unprocessable'}

  /v1/jobs/{id}/pareto:
    get:
      operationId: getJobPareto
      tags: [jobs]
      summary: The Pareto front of a finished trade-off job (its pareto.json).
      description: |
        Every non-dominated feasible point of the run: its evaluation, gains,
        objectives and each flight's metrics, sorted along the first
        objective; the objectives' `metrics`, the hypervolume's `reference`
        point and where each coordinate came from (`objective` or `start`:
        twice the start gains' value), the `start` gains' objectives, the
        front's `hypervolume` and the position of the `knee` (the point
        nearest the ideal corner on log axes scaled to the front; it is what
        `best.json` and a plain export hold). A job of a single cost is
        `409 no_front`.
      parameters:
        - $ref: '#/components/parameters/JobId'
      responses:
        '200':
          description: The front.
          content:
            application/json:
              schema:
                type: object
                required: [metrics, reference, reference_source, start, hypervolume, knee, points]
                properties:
                  objective: {type: string}
                  controller: {type: string}
                  metrics: {type: array, items: {type: string}}
                  reference: {type: array, items: {type: number}}
                  reference_source: {type: array, items: {type: string, enum: [objective, start]}}
                  start: {type: array, items: {type: number}}
                  hypervolume: {type: number}
                  knee: {type: integer, minimum: 0}
                  points:
                    type: array
                    items:
                      type: object
                      properties:
                        evaluation: {type: integer}
                        gains: {type: object}
                        objectives: {type: array, items: {type: number}}
                        scenarios: {type: array, items: {type: object}}
        '400': {$ref: '#/components/responses/BadRequest'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '404': {$ref: '#/components/responses/NotFound'}
        '409': {$ref: '#/components/responses/Conflict'}

  /v1/jobs/{id}/history:
    get:
      operationId: getJobHistory
      tags: [jobs]
      summary: The convergence history, as CSV.
      description: |
        One row per evaluation. A long history is kept gzipped on the
        server; it is served decompressed, the bytes as written.
      parameters:
        - $ref: '#/components/parameters/JobId'
      responses:
        '200':
          description: CSV with a header row.
          content:
            text/csv:
              schema: {type: string}
        '400': {$ref: '#/components/responses/BadRequest'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '404': {$ref: '#/components/responses/NotFound'}
        '409': {$ref: '#/components/responses/Conflict'}

  /v1/jobs/{id}/plots/{name}.png:
    get:
      operationId: getJobPlot
      tags: [jobs]
      summary: A plot of the run, as PNG.
      description: |
        Without `scenario`, a plot of the whole run (e.g. `convergence`; a
        trade-off job also has `pareto`, its front on log-log axes, and
        `hypervolume`, the front's hypervolume after each evaluation); with
        it, one of that scenario's figures (start against tuned). A
        finished job keeps no figures: the first request of one of a
        succeeded job's plots draws them all (a second or so; concurrent
        first requests wait for the same drawing) and they are kept in the
        job's directory, so later requests read them. A job that has not
        succeeded has none: `409`, `job_not_finished` while it is queued or
        running, `no_result` once it failed or was cancelled (as for its
        result).
      parameters:
        - $ref: '#/components/parameters/JobId'
        - name: name
          in: path
          required: true
          description: One of the engine's fixed plot names, e.g. `convergence`.
          schema: {type: string}
        - name: scenario
          in: query
          required: false
          description: A scenario of the job's objective (its name or label).
          schema: {type: string}
      responses:
        '200':
          description: The plot.
          content:
            image/png:
              schema: {type: string, format: binary}
        '400': {$ref: '#/components/responses/BadRequest'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '404': {$ref: '#/components/responses/NotFound'}
        '409': {$ref: '#/components/responses/Conflict'}

  /v1/objectives:
    get:
      operationId: listObjectives
      tags: [objectives]
      summary: The objectives that can be named in a submission.
      responses:
        '200':
          description: Names and descriptions.
          content:
            application/json:
              schema:
                type: object
                required: [objectives]
                properties:
                  objectives:
                    type: array
                    items:
                      type: object
                      required: [name, description]
                      properties:
                        name: {type: string}
                        description: {type: string}
        '400': {$ref: '#/components/responses/BadRequest'}
        '401': {$ref: '#/components/responses/Unauthorized'}

  /v1/objectives/{name}:
    get:
      operationId: getObjective
      tags: [objectives]
      summary: One objective file.
      parameters:
        - name: name
          in: path
          required: true
          schema: {type: string, pattern: '^[a-z0-9_-]{1,64}$'}
      responses:
        '200':
          description: The objective, as its file holds it.
          content:
            application/json:
              schema: {type: object}
        '400': {$ref: '#/components/responses/BadRequest'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '404': {$ref: '#/components/responses/NotFound'}

  /v1/evaluate:
    post:
      operationId: evaluate
      tags: [objectives]
      summary: Evaluate one gains set on one objective, synchronously.
      description: |
        Bounded like a job's evaluation: at most 600 simulated seconds and 16
        scenarios (`422` beyond). At most two evaluations run at once; a call
        that waits more than 30 s for a slot is `429`.
      requestBody:
        required: true
        content:
          application/json:
            schema:
              type: object
              additionalProperties: false
              required: [objective, gains]
              properties:
                objective: {$ref: '#/components/schemas/ObjectiveRef'}
                gains:
                  type: object
                  description: A (possibly partial) gains file.
      responses:
        '200':
          description: The engine's metrics for these gains.
          content:
            application/json:
              schema:
                type: object
                required: [objective, scenarios, sim_seconds, elapsed_seconds, result]
                properties:
                  objective: {type: string}
                  scenarios: {type: integer}
                  sim_seconds: {type: number}
                  elapsed_seconds: {type: number}
                  result: {type: object}
        '400': {$ref: '#/components/responses/BadRequest'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '408': {$ref: '#/components/responses/RequestTimeout'}
        '413': {$ref: '#/components/responses/PayloadTooLarge'}
        '415': {$ref: '#/components/responses/UnsupportedMediaType'}
        '422': {$ref: '#/components/responses/Unprocessable'}
        '429': {$ref: '#/components/responses/TooManyRequests'}

  /healthz:
    get:
      operationId: healthz
      tags: [operations]
      summary: Liveness (needs no token).
      security: []
      responses:
        '200':
          description: Up, and the database answers.
          content:
            application/json:
              schema:
                type: object
                properties:
                  status: {type: string, const: ok}
        '503':
          description: The database does not answer.

  /metrics:
    get:
      operationId: metrics
      tags: [operations]
      summary: Prometheus metrics.
      description: |
        `quadtune_jobs{status}` (gauge, from the database),
        `quadtune_workers_alive` (gauge, from the database: worker processes
        sharing the store seen within a lease),
        `quadtune_evaluations_total` (counter),
        `quadtune_evaluation_duration_seconds{source="job"|"evaluate"}`
        (histogram), and a few gauges and counters about this process.
      responses:
        '200':
          description: Text format 0.0.4.
          content:
            text/plain:
              schema: {type: string}
        '400': {$ref: '#/components/responses/BadRequest'}
        '401': {$ref: '#/components/responses/Unauthorized'}

  /:
    get:
      operationId: getDashboard
      tags: [dashboard]
      summary: The web dashboard (needs no token; it asks for one and sends it as a header).
      description: |
        One HTML page, embedded in the binary, that uses this API: the job
        list, a new-job form, a running job's live progress, a finished
        job's tables, figures and exports, and a comparison of jobs. It is
        served with a Content-Security-Policy that allows scripts, styles
        and connections from this server only, a strong `ETag`
        (`If-None-Match` gets `304`) and gzip when accepted.
      security: []
      responses:
        '200':
          description: The page.
          headers:
            ETag: {schema: {type: string}}
            Content-Security-Policy: {schema: {type: string}}
          content:
            text/html:
              schema: {type: string}
        '304':
          description: Not modified (the `If-None-Match` named the current ETag).

  /dashboard/{name}:
    get:
      operationId: getDashboardAsset
      tags: [dashboard]
      summary: A file of the dashboard (script, style sheet, licence).
      security: []
      parameters:
        - name: name
          in: path
          required: true
          schema:
            type: string
            enum: [app.js, app.css, uPlot.iife.min.js, uPlot.min.css, uPlot-LICENSE.txt]
      responses:
        '200':
          description: The file, with a strong `ETag`; gzip when accepted.
          headers:
            ETag: {schema: {type: string}}
          content:
            text/javascript:
              schema: {type: string}
            text/css:
              schema: {type: string}
            text/plain:
              schema: {type: string}
        '304':
          description: Not modified.
        '404': {$ref: '#/components/responses/NotFound'}

components:
  securitySchemes:
    bearer:
      type: http
      scheme: bearer

  parameters:
    JobId:
      name: id
      in: path
      required: true
      schema: {type: string, pattern: '^[0-9a-f]{32}$'}
    IdempotencyKey:
      name: Idempotency-Key
      in: header
      required: false
      description: |
        1 to 255 visible ASCII characters (`!` to `~`, no spaces), chosen by
        the client; anything else is `400 invalid_idempotency_key`.
      schema: {type: string, minLength: 1, maxLength: 255, pattern: '^[!-~]{1,255}$'}

  responses:
    BadRequest:
      description: Malformed JSON, a bad query parameter or header.
      content:
        application/json:
          schema: {$ref: '#/components/schemas/Error'}
    Unauthorized:
      description: Missing or wrong bearer token.
      headers:
        WWW-Authenticate:
          schema: {type: string}
      content:
        application/json:
          schema: {$ref: '#/components/schemas/Error'}
    NotFound:
      description: No such job, objective, plot or artefact.
      content:
        application/json:
          schema: {$ref: '#/components/schemas/Error'}
    Conflict:
      description: The job is not in a state that allows this.
      content:
        application/json:
          schema: {$ref: '#/components/schemas/Error'}
    RequestTimeout:
      description: The body did not arrive whole within 5 s (`request_timeout`); the connection is closed.
      headers:
        Connection:
          schema: {type: string, const: close}
      content:
        application/json:
          schema: {$ref: '#/components/schemas/Error'}
    PayloadTooLarge:
      description: The body is over 1 MiB.
      content:
        application/json:
          schema: {$ref: '#/components/schemas/Error'}
    UnsupportedMediaType:
      description: The body is not sent as application/json.
      content:
        application/json:
          schema: {$ref: '#/components/schemas/Error'}
    Unprocessable:
      description: Wrong types, unknown or missing fields, a key given twice in an object, a number out of a double's range (such as 1e400), values the engine refuses, or over a limit; `field` names the value where one is at fault.
      content:
        application/json:
          schema: {$ref: '#/components/schemas/Error'}
    TooManyRequests:
      description: The queue is full (or every evaluation slot stayed busy).
      headers:
        Retry-After:
          schema: {type: integer}
      content:
        application/json:
          schema: {$ref: '#/components/schemas/Error'}

  schemas:
    Error:
      type: object
      required: [error]
      properties:
        error:
          type: object
          required: [code, message, field]
          properties:
            code:
              type: string
              description: |
                Machine-readable: invalid_json, invalid_request, limit_exceeded,
                unknown_objective, unknown_optimizer, unknown_cmaes_strategy,
                invalid_cmaes_strategy, too_many_flights, invalid_objective (every
                objective validation failure, e.g. inverted or equal bounds,
                with `field` naming the offending value such as
                `objective.space[0].low[0]`), invalid_budget, invalid_gains,
                job_not_found, queue_full, unauthorized, payload_too_large,
                malformed_request, request_head_too_large, uri_too_long, …
            message: {type: string}
            field:
              type: [string, 'null']
              description: Dotted path of the offending field, when there is one.

    JobStatus:
      type: string
      enum: [queued, running, succeeded, failed, cancelled]

    ObjectiveRef:
      description: The name of an objective (see `GET /v1/objectives`) or an inline objective.
      oneOf:
        - type: string
          pattern: '^[a-z0-9_-]{1,64}$'
        - type: object

    JobSubmission:
      type: object
      additionalProperties: false
      required: [objective]
      properties:
        objective: {$ref: '#/components/schemas/ObjectiveRef'}
        optimizer:
          type: [string, 'null']
          description: "Overrides the objective's optimiser: cmaes (CMA-ES restarting in its default regime), ipop-cmaes, bipop-cmaes, cmaes-no-restart, lq-cmaes (CMA-ES with a linear-quadratic surrogate), nelder-mead, pso, sa, de, random, nsga2 or sms-emoa (an objective with several objectives takes nsga2, sms-emoa or random)."
        budget:
          type: [integer, 'null']
          minimum: 1
          maximum: 100000
        seed:
          type: [integer, 'null']
          minimum: 0
        warm_start:
          type: [string, 'null']
          description: |
            The id of a succeeded single-objective job to start from: its best
            gains are evaluated first and, when both jobs run CMA-ES, the
            search continues from its final mean, step size and covariance
            (`optimizer-state.json` in its run directory; copied into this
            job at submission). Its search space must be this objective's,
            dimension by dimension (gain, bounds, scale): a 422 naming
            `warm_start` otherwise, as for an unknown job; a 409 while that
            job has not succeeded.
        cmaes_strategy:
          type: [string, 'null']
          enum: [model, dd, recall, orthogonal, active, tutorial, null]
          description: |
            CMA-ES's update, sampling and box handling, for the CMA-ES
            optimisers (cmaes, ipop-cmaes, bipop-cmaes, cmaes-no-restart,
            lq-cmaes): `model` (`dd`, and once the run's exact costs
            support a full quadratic model, one sample a generation is the
            step toward its minimum; the default), `dd` (`recall` with
            diagonal decoding: the covariance is `D C D`, per-coordinate
            scales `D` learnt faster than `C`), `recall` (`orthogonal`, and the mean
            goes back to the run's best point once the distribution has
            left it behind), `orthogonal` (active CMA with pycma's box
            transform, each generation's samples in orthogonal directions),
            `active` (the same with independent samples) or `tutorial`
            (Hansen's tutorial, samples projected onto the box; quadtune's
            CMA-ES before the strategies existed). A 422 naming
            `cmaes_strategy` for another optimiser
            (`invalid_cmaes_strategy`) or another name
            (`unknown_cmaes_strategy`).

    Progress:
      type: object
      properties:
        evaluations: {type: integer}
        budget: {type: integer}
        fraction: {type: number}
        best_cost: {type: [number, 'null']}
        elapsed_seconds:
          type: [number, 'null']
          description: Since the job's current (or last) attempt started, to its end once finished; null before it started.
        evaluations_per_second:
          type: [number, 'null']
          description: |
            The evaluations the current attempt made itself over
            `elapsed_seconds`: an attempt that resumed from a checkpoint
            (`attempt` 2, …) does not count the checkpoint's evaluations,
            made by an earlier one. Null while queued and until the attempt
            has made an evaluation.
        seconds_left:
          type: [number, 'null']
          description: Estimated from the rate so far; 0 once finished, null while queued or without a rate.
        hypervolume:
          type: number
          description: |
            Only in the `progress` events of a trade-off job (an objective with
            `objectives`): the hypervolume of the front found so far, against
            the run's reference point (see `GET /v1/jobs/{id}/pareto`).
        restart:
          type: object
          additionalProperties: false
          required: [index, reason]
          description: |
            Only in the `progress` events of a CMA-ES job that has restarted:
            the current run (1 for the first restart, …) and why the previous
            run stopped (one of Hansen's termination criteria). `history.csv`
            has the same in its `restart` and `restart_reason` columns.
          properties:
            index: {type: integer, minimum: 1}
            reason:
              type: string
              enum: [tol-fun, tol-fun-hist, flat-fitness, tol-x, tol-up-sigma, condition-cov, no-effect-axis, no-effect-coord, stagnation, small-budget, eigen-failed]
        proposals:
          type: integer
          minimum: 1
          description: |
            Only in the live `progress` events of a CMA-ES job of the `model`
            strategy (the default) once its quadratic model has proposed a
            point: how many of the evaluations so far were the model's
            proposals rather than samples, an interrupted attempt's included.
            `history.csv` marks each in its `proposal` column.
        recent:
          type: array
          description: |
            Only in `progress` events: the evaluations reported since the
            previous event, each as `[evaluation number (from 1), cost]`, in
            order (at most 4096 per event; a subscriber that fell behind
            misses some). The cost is what the optimiser saw: for a raced
            candidate, the lower bound at which it stopped flying.
          maxItems: 4096
          items:
            type: array
            prefixItems: [{type: integer, minimum: 1}, {type: number}]
            minItems: 2
            maxItems: 2

    Job:
      type: object
      required: [id, status, progress]
      properties:
        id: {type: string, pattern: '^[0-9a-f]{32}$'}
        status: {$ref: '#/components/schemas/JobStatus'}
        objective: {type: [string, 'null']}
        optimizer: {type: [string, 'null']}
        cmaes_strategy:
          type: string
          enum: [model, dd, recall, orthogonal, active, tutorial]
          description: A CMA-ES job's strategy, the default written out; absent for other optimisers.
        budget: {type: [integer, 'null']}
        seed: {type: [integer, 'null']}
        scenarios: {type: [integer, 'null']}
        sim_seconds_per_eval: {type: [number, 'null']}
        created_at: {type: string, format: date-time}
        started_at: {type: [string, 'null'], format: date-time}
        finished_at: {type: [string, 'null'], format: date-time}
        attempt:
          type: integer
          description: >-
            How many times the job was started. A job interrupted (its worker was
            killed, or its lease expired) runs again as the next attempt, resuming from
            its last checkpoint when its optimiser writes them
            (CMA-ES, lq-CMA-ES, DE, random search on one cost; the others start again
            from the first evaluation); the result is the same either way.
        cancel_requested: {type: boolean}
        error: {type: [string, 'null']}
        best_cost: {type: [number, 'null']}
        progress: {$ref: '#/components/schemas/Progress'}
        links:
          type: object
          additionalProperties: {type: string}

    Result:
      type: object
      description: What the engine reports for a finished run.
      properties:
        gains:
          type: object
          description: The tuned gains, in the gains-file schema.
        table:
          type: string
          description: The tuned table, Markdown.
        scenarios:
          type: array
          items:
            type: object
            properties:
              name: {type: string}
              before: {type: object}
              after: {type: object}
        best_cost: {type: number}
        baseline_cost: {type: number}
