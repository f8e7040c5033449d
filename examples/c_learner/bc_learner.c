/* A behaviour-cloning learner for teleolearn in C, written from docs/contract.md alone.
 *
 * It stores every transition durably (SQLite, synchronous=FULL, idempotent on (run_id, episode_id, step)),
 * acknowledges only after the commit, makes a new version after each complete episode, and answers policy
 * queries with a k-nearest-neighbour vote over the operator's decisions (q = 1 - the vote share: the
 * arg-min is the vote's winner). It publishes no weights and says so on the weights key.
 *
 *   bc_learner --connect tcp/127.0.0.1:7447 --namespace default --data-dir data [--instance c]
 *   bc_learner --config data/config.json [--instance c]   (the file make up writes; only bus.connect[0],
 *                                                         bus.namespace and store.data_dir are read)
 *
 * Zenoh: zenoh-c 1.x (see zenoh_min.h); msgpack: msgpack-c; store: SQLite.
 */
#include <math.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <msgpack.h>
#include <sqlite3.h>

#include "zenoh_min.h"

enum { N_ACTIONS = 3, K = 5, MAX_ITEMS = 4096 };
static const double ANGLE_WEIGHT = 2.0; /* an angle-feature unit counts this many distance units */

static sqlite3 *db;
static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;
static volatile sig_atomic_t stopping = 0;

/* ---- msgpack reading ------------------------------------------------------------------------------ */

static const msgpack_object *field(const msgpack_object *map, const char *key) {
    if (map->type != MSGPACK_OBJECT_MAP) return NULL;
    size_t n = strlen(key);
    for (uint32_t i = 0; i < map->via.map.size; i++) {
        const msgpack_object *k = &map->via.map.ptr[i].key;
        if (k->type == MSGPACK_OBJECT_STR && k->via.str.size == n && memcmp(k->via.str.ptr, key, n) == 0)
            return &map->via.map.ptr[i].val;
    }
    return NULL;
}

static int is_str(const msgpack_object *o, const char *want) { /* want NULL: any string */
    if (!o || o->type != MSGPACK_OBJECT_STR) return 0;
    return !want || (o->via.str.size == strlen(want) && memcmp(o->via.str.ptr, want, o->via.str.size) == 0);
}

static int as_number(const msgpack_object *o, double *out) {
    if (!o) return 0;
    switch (o->type) {
    case MSGPACK_OBJECT_POSITIVE_INTEGER: *out = (double)o->via.u64; return 1;
    case MSGPACK_OBJECT_NEGATIVE_INTEGER: *out = (double)o->via.i64; return 1;
    case MSGPACK_OBJECT_FLOAT32:
    case MSGPACK_OBJECT_FLOAT64: *out = o->via.f64; return isfinite(o->via.f64);
    default: return 0;
    }
}

static int as_uint(const msgpack_object *o, uint64_t *out) {
    if (!o || o->type != MSGPACK_OBJECT_POSITIVE_INTEGER) return 0;
    *out = o->via.u64;
    return 1;
}

static int numbers(const msgpack_object *o, double *out, uint32_t n) { /* an array of exactly n numbers */
    if (!o || o->type != MSGPACK_OBJECT_ARRAY || o->via.array.size != n) return 0;
    for (uint32_t i = 0; i < n; i++)
        if (!as_number(&o->via.array.ptr[i], &out[i])) return 0;
    return 1;
}

static int all_finite(const msgpack_object *o) { /* the contract: a NaN or infinity anywhere rejects */
    switch (o->type) {
    case MSGPACK_OBJECT_FLOAT32:
    case MSGPACK_OBJECT_FLOAT64: return isfinite(o->via.f64);
    case MSGPACK_OBJECT_ARRAY:
        for (uint32_t i = 0; i < o->via.array.size; i++)
            if (!all_finite(&o->via.array.ptr[i])) return 0;
        return 1;
    case MSGPACK_OBJECT_MAP:
        for (uint32_t i = 0; i < o->via.map.size; i++)
            if (!all_finite(&o->via.map.ptr[i].val)) return 0;
        return 1;
    default: return 1;
    }
}

static int is_message(const msgpack_object *o, const char *type) {
    uint64_t v;
    return o->type == MSGPACK_OBJECT_MAP && as_uint(field(o, "v"), &v) && v == 1 && is_str(field(o, "type"), type)
           && all_finite(o);
}

/* ---- replies ---------------------------------------------------------------------------------------- */

static void pack_str(msgpack_packer *pk, const char *s) {
    msgpack_pack_str(pk, strlen(s));
    msgpack_pack_str_body(pk, s, strlen(s));
}

static void reply_buffer(const z_loaned_query_t *query, msgpack_sbuffer *buf) {
    z_owned_bytes_t payload;
    z_bytes_copy_from_buf(&payload, (const uint8_t *)buf->data, buf->size);
    z_query_reply(query, z_query_keyexpr(query), &payload, NULL);
}

static void reply_error(const z_loaned_query_t *query, const char *why) {
    msgpack_sbuffer buf;
    msgpack_sbuffer_init(&buf);
    msgpack_packer pk;
    msgpack_packer_init(&pk, &buf, msgpack_sbuffer_write);
    msgpack_pack_map(&pk, 3);
    pack_str(&pk, "v"); msgpack_pack_int(&pk, 1);
    pack_str(&pk, "type"); pack_str(&pk, "error");
    pack_str(&pk, "error"); pack_str(&pk, why);
    reply_buffer(query, &buf);
    msgpack_sbuffer_destroy(&buf);
}

/* The query's payload decoded into u, or NULL if it is not one msgpack object. The objects in u point into
 * the returned copy of the payload (msgpack-c does not copy strings): free it only after u is done with. */
static char *unpack_query(const z_loaned_query_t *query, msgpack_unpacked *u) {
    const z_loaned_bytes_t *bytes = z_query_payload(query);
    if (!bytes) return NULL;
    z_owned_slice_t slice;
    if (z_bytes_to_slice(bytes, &slice) != 0) return NULL;
    const z_loaned_slice_t *s = z_slice_loan(&slice);
    size_t len = z_slice_len(s), off = 0;
    char *copy = malloc(len ? len : 1);
    memcpy(copy, z_slice_data(s), len);
    z_slice_drop(&slice);
    if (msgpack_unpack_next(u, copy, len, &off) != MSGPACK_UNPACK_SUCCESS || off != len) {
        free(copy);
        return NULL;
    }
    return copy;
}

/* ---- the store ---------------------------------------------------------------------------------------- */

static int exec(const char *sql) {
    char *err = NULL;
    if (sqlite3_exec(db, sql, NULL, NULL, &err) != SQLITE_OK) {
        fprintf(stderr, "sqlite: %s (%s)\n", err, sql);
        sqlite3_free(err);
        return 0;
    }
    return 1;
}

static int open_store(const char *dir) {
    char path[4096];
    snprintf(path, sizeof path, "%s/learner.sqlite", dir);
    if (sqlite3_open(path, &db) != SQLITE_OK) return 0;
    return exec("PRAGMA journal_mode=WAL") && exec("PRAGMA synchronous=FULL")
           && exec("CREATE TABLE IF NOT EXISTS transitions (run_id TEXT, episode_id TEXT, step INTEGER, s0 REAL, "
                   "s1 REAL, a INTEGER, t0 REAL, t1 REAL, cost REAL, terminal INTEGER, decided_by TEXT, "
                   "PRIMARY KEY (run_id, episode_id, step))")
           && exec("CREATE TABLE IF NOT EXISTS episodes (run_id TEXT, episode_id TEXT, steps INTEGER, "
                   "trained INTEGER DEFAULT 0, PRIMARY KEY (run_id, episode_id))")
           && exec("CREATE TABLE IF NOT EXISTS versions (version INTEGER PRIMARY KEY, run_id TEXT, examples INTEGER)");
}

static long long one_int(const char *sql, const char *text) {
    sqlite3_stmt *st;
    long long v = 0;
    sqlite3_prepare_v2(db, sql, -1, &st, NULL);
    if (text) sqlite3_bind_text(st, 1, text, -1, SQLITE_TRANSIENT);
    if (sqlite3_step(st) == SQLITE_ROW) v = sqlite3_column_int64(st, 0);
    sqlite3_finalize(st);
    return v;
}

static void bind_str(sqlite3_stmt *st, int i, const msgpack_object *o) {
    sqlite3_bind_text(st, i, o->via.str.ptr, (int)o->via.str.size, SQLITE_TRANSIENT);
}

typedef struct {
    const msgpack_object *run, *episode, *decided_by;
    uint64_t step, a;
    double s[2], s2[2], cost, pose[3], pose2[3];
    int terminal;
} Transition;

static int parse_transition(const msgpack_object *o, Transition *t) {
    const msgpack_object *term = field(o, "terminal");
    t->run = field(o, "run_id");
    t->episode = field(o, "episode_id");
    t->decided_by = field(o, "decided_by");
    if (!is_message(o, "transition") || !is_str(t->run, NULL) || !is_str(t->episode, NULL)
        || !as_uint(field(o, "step"), &t->step) || !as_uint(field(o, "a"), &t->a) || t->a >= N_ACTIONS
        || !numbers(field(o, "s"), t->s, 2) || !numbers(field(o, "s2"), t->s2, 2)
        || !as_number(field(o, "cost"), &t->cost) || !term || term->type != MSGPACK_OBJECT_BOOLEAN
        || !(is_str(t->decided_by, "operator") || is_str(t->decided_by, "agent") || is_str(t->decided_by, "override"))
        || !numbers(field(o, "pose"), t->pose, 3) || !numbers(field(o, "pose2"), t->pose2, 3))
        return 0;
    t->terminal = term->via.boolean;
    return 1;
}

static int valid_episode_end(const msgpack_object *o) {
    uint64_t n;
    return is_message(o, "episode_end") && is_str(field(o, "run_id"), NULL) && is_str(field(o, "episode_id"), NULL)
           && as_uint(field(o, "steps"), &n) && as_uint(field(o, "episode"), &n);
}

/* Store one transition; returns NULL or why it is rejected. */
static const char *put_transition(const Transition *t) {
    sqlite3_stmt *st;
    sqlite3_prepare_v2(db, "SELECT s0, s1, a, t0, t1, cost, terminal, decided_by FROM transitions "
                           "WHERE run_id=? AND episode_id=? AND step=?", -1, &st, NULL);
    bind_str(st, 1, t->run);
    bind_str(st, 2, t->episode);
    sqlite3_bind_int64(st, 3, (sqlite3_int64)t->step);
    const char *why = NULL;
    if (sqlite3_step(st) == SQLITE_ROW) {
        const char *who = (const char *)sqlite3_column_text(st, 7);
        int same = sqlite3_column_double(st, 0) == t->s[0] && sqlite3_column_double(st, 1) == t->s[1]
                   && (uint64_t)sqlite3_column_int64(st, 2) == t->a && sqlite3_column_double(st, 3) == t->s2[0]
                   && sqlite3_column_double(st, 4) == t->s2[1] && sqlite3_column_double(st, 5) == t->cost
                   && sqlite3_column_int(st, 6) == t->terminal && strlen(who) == t->decided_by->via.str.size
                   && memcmp(who, t->decided_by->via.str.ptr, strlen(who)) == 0;
        why = same ? NULL : "duplicate key with different content";
        sqlite3_finalize(st);
        return why;
    }
    sqlite3_finalize(st);
    sqlite3_prepare_v2(db, "INSERT INTO transitions VALUES (?,?,?,?,?,?,?,?,?,?,?)", -1, &st, NULL);
    bind_str(st, 1, t->run);
    bind_str(st, 2, t->episode);
    sqlite3_bind_int64(st, 3, (sqlite3_int64)t->step);
    sqlite3_bind_double(st, 4, t->s[0]);
    sqlite3_bind_double(st, 5, t->s[1]);
    sqlite3_bind_int64(st, 6, (sqlite3_int64)t->a);
    sqlite3_bind_double(st, 7, t->s2[0]);
    sqlite3_bind_double(st, 8, t->s2[1]);
    sqlite3_bind_double(st, 9, t->cost);
    sqlite3_bind_int(st, 10, t->terminal);
    bind_str(st, 11, t->decided_by);
    why = sqlite3_step(st) == SQLITE_DONE ? NULL : "store error";
    sqlite3_finalize(st);
    return why;
}

static const char *put_episode_end(const msgpack_object *o) {
    uint64_t steps = 0;
    as_uint(field(o, "steps"), &steps);
    sqlite3_stmt *st;
    sqlite3_prepare_v2(db, "SELECT steps FROM episodes WHERE run_id=? AND episode_id=?", -1, &st, NULL);
    bind_str(st, 1, field(o, "run_id"));
    bind_str(st, 2, field(o, "episode_id"));
    if (sqlite3_step(st) == SQLITE_ROW) {
        const char *why = (uint64_t)sqlite3_column_int64(st, 0) == steps ? NULL : "episode end with a different step count";
        sqlite3_finalize(st);
        return why;
    }
    sqlite3_finalize(st);
    sqlite3_prepare_v2(db, "INSERT INTO episodes (run_id, episode_id, steps) VALUES (?,?,?)", -1, &st, NULL);
    bind_str(st, 1, field(o, "run_id"));
    bind_str(st, 2, field(o, "episode_id"));
    sqlite3_bind_int64(st, 3, (sqlite3_int64)steps);
    const char *why = sqlite3_step(st) == SQLITE_DONE ? NULL : "store error";
    sqlite3_finalize(st);
    return why;
}

/* After each complete, untrained episode: a new version over the operator's decisions of its run. */
static void train_pending(void) {
    sqlite3_stmt *st;
    sqlite3_prepare_v2(db, "SELECT e.run_id FROM episodes e WHERE e.trained=0 AND e.steps=(SELECT COUNT(*) FROM "
                           "transitions t WHERE t.run_id=e.run_id AND t.episode_id=e.episode_id) ORDER BY rowid DESC "
                           "LIMIT 1", -1, &st, NULL);
    if (sqlite3_step(st) != SQLITE_ROW) {
        sqlite3_finalize(st);
        return;
    }
    char run[512];
    snprintf(run, sizeof run, "%s", (const char *)sqlite3_column_text(st, 0));
    sqlite3_finalize(st);
    exec("BEGIN IMMEDIATE");
    sqlite3_prepare_v2(db, "UPDATE episodes SET trained=1 WHERE run_id=? AND steps=(SELECT COUNT(*) FROM transitions t "
                           "WHERE t.run_id=episodes.run_id AND t.episode_id=episodes.episode_id)", -1, &st, NULL);
    sqlite3_bind_text(st, 1, run, -1, SQLITE_TRANSIENT);
    sqlite3_step(st);
    sqlite3_finalize(st);
    long long examples = one_int("SELECT COUNT(*) FROM transitions WHERE decided_by != 'agent' AND "
                                 "(run_id=?1 OR run_id LIKE 'dataset:%')", run);
    sqlite3_prepare_v2(db, "INSERT INTO versions VALUES ((SELECT COALESCE(MAX(version), 0) + 1 FROM versions), ?, ?)",
                       -1, &st, NULL);
    sqlite3_bind_text(st, 1, run, -1, SQLITE_TRANSIENT);
    sqlite3_bind_int64(st, 2, examples);
    sqlite3_step(st);
    sqlite3_finalize(st);
    exec("COMMIT");
}

/* ---- the queryables ------------------------------------------------------------------------------------ */

static void on_ingest(z_loaned_query_t *query, void *ctx) {
    (void)ctx;
    msgpack_unpacked u;
    msgpack_unpacked_init(&u);
    const msgpack_object *items = NULL;
    char *payload = unpack_query(query, &u);
    if (payload && is_message(&u.data, "ingest")) items = field(&u.data, "items");
    int ok = items && items->type == MSGPACK_OBJECT_ARRAY && items->via.array.size <= MAX_ITEMS;
    static Transition parsed[MAX_ITEMS];
    for (uint32_t i = 0; ok && i < items->via.array.size; i++) { /* any malformed item rejects the whole query */
        const msgpack_object *it = &items->via.array.ptr[i];
        ok = is_str(field(it, "type"), "transition") ? parse_transition(it, &parsed[i]) : valid_episode_end(it);
    }
    if (!ok) {
        reply_error(query, "expected an ingest of valid transitions and episode ends, all numbers finite");
        msgpack_unpacked_destroy(&u);
        free(payload);
        return;
    }
    uint32_t n = items->via.array.size;
    const char *why[MAX_ITEMS];
    pthread_mutex_lock(&lock);
    int committed = exec("BEGIN IMMEDIATE");
    for (uint32_t i = 0; committed && i < n; i++) {
        const msgpack_object *it = &items->via.array.ptr[i];
        why[i] = is_str(field(it, "type"), "transition") ? put_transition(&parsed[i]) : put_episode_end(it);
    }
    committed = committed && exec("COMMIT"); /* acks only after this: the rows are on disk */
    if (committed) train_pending();
    else exec("ROLLBACK");
    pthread_mutex_unlock(&lock);
    if (!committed) {
        reply_error(query, "the store could not commit");
        msgpack_unpacked_destroy(&u);
        free(payload);
        return;
    }
    uint32_t n_rejected = 0;
    for (uint32_t i = 0; i < n; i++) n_rejected += why[i] != NULL;
    msgpack_sbuffer buf;
    msgpack_sbuffer_init(&buf);
    msgpack_packer pk;
    msgpack_packer_init(&pk, &buf, msgpack_sbuffer_write);
    msgpack_pack_map(&pk, 4);
    pack_str(&pk, "v"); msgpack_pack_int(&pk, 1);
    pack_str(&pk, "type"); pack_str(&pk, "ingest_reply");
    pack_str(&pk, "acked");
    msgpack_pack_array(&pk, n - n_rejected);
    for (uint32_t i = 0; i < n; i++)
        if (!why[i]) msgpack_pack_uint32(&pk, i);
    pack_str(&pk, "rejected");
    msgpack_pack_array(&pk, n_rejected);
    for (uint32_t i = 0; i < n; i++) {
        if (!why[i]) continue;
        msgpack_pack_map(&pk, 2);
        pack_str(&pk, "index"); msgpack_pack_uint32(&pk, i);
        pack_str(&pk, "reason"); pack_str(&pk, why[i]);
    }
    reply_buffer(query, &buf);
    msgpack_sbuffer_destroy(&buf);
    msgpack_unpacked_destroy(&u);
    free(payload);
}

typedef struct { double s0, s1; int a; } Example;

/* The examples a version votes with: the first n operator decisions of its run, in the order stored. */
static int load_examples(long long version, Example **out, long long *n) {
    sqlite3_stmt *st;
    sqlite3_prepare_v2(db, "SELECT run_id, examples FROM versions WHERE version=?", -1, &st, NULL);
    sqlite3_bind_int64(st, 1, version);
    if (sqlite3_step(st) != SQLITE_ROW) {
        sqlite3_finalize(st);
        return 0;
    }
    char run[512];
    snprintf(run, sizeof run, "%s", (const char *)sqlite3_column_text(st, 0));
    *n = sqlite3_column_int64(st, 1);
    sqlite3_finalize(st);
    *out = calloc((size_t)(*n > 0 ? *n : 1), sizeof(Example));
    sqlite3_prepare_v2(db, "SELECT s0, s1, a FROM transitions WHERE decided_by != 'agent' AND "
                           "(run_id=?1 OR run_id LIKE 'dataset:%') ORDER BY rowid LIMIT ?2", -1, &st, NULL);
    sqlite3_bind_text(st, 1, run, -1, SQLITE_TRANSIENT);
    sqlite3_bind_int64(st, 2, *n);
    long long i = 0;
    while (i < *n && sqlite3_step(st) == SQLITE_ROW) {
        (*out)[i].s0 = sqlite3_column_double(st, 0);
        (*out)[i].s1 = sqlite3_column_double(st, 1);
        (*out)[i].a = sqlite3_column_int(st, 2);
        i++;
    }
    *n = i;
    sqlite3_finalize(st);
    return 1;
}

/* 1 - the share of the K nearest examples (the angle wraps) that chose each action. */
static void vote(const Example *ex, long long n, double s0, double s1, double q[N_ACTIONS]) {
    long long best[K];
    double dist[K];
    int found = 0;
    for (long long i = 0; i < n; i++) {
        double da = fabs(s1 - ex[i].s1);
        da = (da < 1.0 - da ? da : 1.0 - da) * ANGLE_WEIGHT;
        double d = (s0 - ex[i].s0) * (s0 - ex[i].s0) + da * da;
        int j = found < K ? found++ : K;
        if (j == K && d >= dist[K - 1]) continue;
        if (j == K) j = K - 1;
        while (j > 0 && dist[j - 1] > d) { dist[j] = dist[j - 1]; best[j] = best[j - 1]; j--; }
        dist[j] = d;
        best[j] = i;
    }
    for (int b = 0; b < N_ACTIONS; b++) q[b] = 1.0;
    for (int j = 0; j < found; j++) q[ex[best[j]].a] -= 1.0 / found;
}

static void on_policy(z_loaned_query_t *query, void *ctx) {
    (void)ctx;
    msgpack_unpacked u;
    msgpack_unpacked_init(&u);
    const msgpack_object *states = NULL, *pin = NULL;
    char *payload = unpack_query(query, &u);
    if (payload && is_message(&u.data, "policy_query")) {
        states = field(&u.data, "states");
        pin = field(&u.data, "version");
    }
    int ok = states && states->type == MSGPACK_OBJECT_ARRAY;
    double s[2];
    for (uint32_t i = 0; ok && i < states->via.array.size; i++) ok = numbers(&states->via.array.ptr[i], s, 2);
    uint64_t pinned = 0;
    if (ok && pin && pin->type != MSGPACK_OBJECT_NIL) ok = as_uint(pin, &pinned);
    if (!ok) {
        reply_error(query, "expected a policy query with finite states");
        msgpack_unpacked_destroy(&u);
        free(payload);
        return;
    }
    pthread_mutex_lock(&lock);
    long long version = pinned ? (long long)pinned : one_int("SELECT COALESCE(MAX(version), 0) FROM versions", NULL);
    Example *ex = NULL;
    long long n = 0;
    int have = version > 0 && load_examples(version, &ex, &n);
    pthread_mutex_unlock(&lock);
    if (!have) {
        char why[128];
        snprintf(why, sizeof why, version == 0 ? "no policy yet" : "no policy version %lld", version);
        reply_error(query, why);
        msgpack_unpacked_destroy(&u);
        free(payload);
        return;
    }
    msgpack_sbuffer buf;
    msgpack_sbuffer_init(&buf);
    msgpack_packer pk;
    msgpack_packer_init(&pk, &buf, msgpack_sbuffer_write);
    msgpack_pack_map(&pk, 4);
    pack_str(&pk, "v"); msgpack_pack_int(&pk, 1);
    pack_str(&pk, "type"); pack_str(&pk, "policy_reply");
    pack_str(&pk, "version"); msgpack_pack_int64(&pk, version);
    pack_str(&pk, "q");
    msgpack_pack_array(&pk, states->via.array.size);
    for (uint32_t i = 0; i < states->via.array.size; i++) {
        double q[N_ACTIONS];
        numbers(&states->via.array.ptr[i], s, 2);
        vote(ex, n, s[0], s[1], q);
        msgpack_pack_array(&pk, N_ACTIONS);
        for (int b = 0; b < N_ACTIONS; b++) msgpack_pack_double(&pk, q[b]);
    }
    free(ex);
    reply_buffer(query, &buf);
    msgpack_sbuffer_destroy(&buf);
    msgpack_unpacked_destroy(&u);
    free(payload);
}

static void on_weights(z_loaned_query_t *query, void *ctx) {
    (void)ctx;
    reply_error(query, "this learner publishes no weights (policy only): ask learner/policy");
}

/* ---- main ---------------------------------------------------------------------------------------------- */

static void on_signal(int sig) { (void)sig; stopping = 1; }

/* Started by teleolearn's supervisor (it names itself in TELEOLEARN_SUPERVISOR): stop once it is gone.
   Its children run in their own session, so nothing else would stop this one. */
static int supervisor_gone(void) {
    const char *pid = getenv("TELEOLEARN_SUPERVISOR");
    return pid && *pid && getppid() != (pid_t)atol(pid);
}

static const char *arg(int argc, char **argv, const char *name, const char *otherwise) {
    for (int i = 1; i + 1 < argc; i++)
        if (strcmp(argv[i], name) == 0) return argv[i + 1];
    return otherwise;
}

static int serve(const z_loaned_session_t *s, z_owned_queryable_t *q, const char *ns, const char *what,
                 void (*handler)(z_loaned_query_t *, void *)) {
    char key[512];
    snprintf(key, sizeof key, "tl/%s/learner/%s", ns, what);
    z_view_keyexpr_t ke;
    z_owned_closure_query_t closure;
    if (z_view_keyexpr_from_str(&ke, key) != 0) return 0;
    z_closure_query(&closure, handler, NULL, NULL);
    return z_declare_queryable(s, q, z_view_keyexpr_loan(&ke), &closure, NULL) == 0;
}

/* The string value of "key" in a JSON file (the first one; for a list, its first string), or NULL. */
static const char *json_string(const char *text, const char *key, char *out, size_t size) {
    char quoted[128];
    snprintf(quoted, sizeof quoted, "\"%s\"", key);
    const char *p = strstr(text, quoted);
    if (!p || !(p = strchr(p + strlen(quoted), '"'))) return NULL;
    const char *end = strchr(++p, '"');
    if (!end || (size_t)(end - p) >= size) return NULL;
    memcpy(out, p, (size_t)(end - p));
    out[end - p] = 0;
    return out;
}

static char cfg_connect[512], cfg_ns[256], cfg_dir[2048];

static void read_config(const char *path) {
    FILE *f = fopen(path, "rb");
    if (!f) return;
    static char text[1 << 20];
    size_t n = fread(text, 1, sizeof text - 1, f);
    text[n] = 0;
    fclose(f);
    json_string(text, "connect", cfg_connect, sizeof cfg_connect);
    json_string(text, "namespace", cfg_ns, sizeof cfg_ns);
    json_string(text, "data_dir", cfg_dir, sizeof cfg_dir);
}

int main(int argc, char **argv) {
    const char *config_file = arg(argc, argv, "--config", NULL);
    if (config_file) read_config(config_file);
    const char *connect = arg(argc, argv, "--connect", cfg_connect[0] ? cfg_connect : "tcp/127.0.0.1:7447");
    const char *ns = arg(argc, argv, "--namespace", cfg_ns[0] ? cfg_ns : "default");
    const char *instance = arg(argc, argv, "--instance", "c");
    if (!open_store(arg(argc, argv, "--data-dir", cfg_dir[0] ? cfg_dir : "data"))) {
        fprintf(stderr, "bc_learner: cannot open the store\n");
        return 1;
    }
    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);
    char endpoints[1024];
    snprintf(endpoints, sizeof endpoints, "[\"%s\"]", connect);
    z_owned_config_t config;
    z_config_default(&config);
    zc_config_insert_json5(z_config_loan_mut(&config), "mode", "\"client\"");
    zc_config_insert_json5(z_config_loan_mut(&config), "scouting/multicast/enabled", "false");
    zc_config_insert_json5(z_config_loan_mut(&config), "connect/endpoints", endpoints);
    static z_owned_session_t session;
    if (z_open(&session, &config, NULL) != 0) {
        fprintf(stderr, "bc_learner: cannot open a zenoh session to %s\n", connect);
        return 1;
    }
    const z_loaned_session_t *s = z_session_loan(&session);
    static z_owned_queryable_t ingest, policy, weights;
    static z_owned_liveliness_token_t token;
    char alive[512];
    snprintf(alive, sizeof alive, "tl/%s/alive/learner/%s", ns, instance);
    z_view_keyexpr_t alive_ke;
    if (!serve(s, &ingest, ns, "ingest", on_ingest) || !serve(s, &policy, ns, "policy", on_policy)
        || !serve(s, &weights, ns, "weights", on_weights) || z_view_keyexpr_from_str(&alive_ke, alive) != 0
        || z_liveliness_declare_token(s, &token, z_view_keyexpr_loan(&alive_ke), NULL) != 0) {
        fprintf(stderr, "bc_learner: cannot declare its keys\n");
        return 1;
    }
    fprintf(stderr, "bc_learner up: namespace %s, router %s\n", ns, connect);
    while (!stopping && !supervisor_gone()) usleep(200000); /* a signal cuts the sleep short */
    z_liveliness_token_drop(&token);
    z_queryable_drop(&weights);
    z_queryable_drop(&policy);
    z_queryable_drop(&ingest);
    z_session_drop(&session);
    sqlite3_close(db);
    return 0;
}
