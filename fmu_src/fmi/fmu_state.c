/* FMU states: the state objects and their serialization (fmu_instance.h). */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmu_internal.h"
#include "state.h"

/* Serialized FMU state, format version 2 (FMU_STATE_VERSION).  Little-endian,
 * written field by field with the codec of state.h (u32, u64 as 4 or 8 bytes
 * least significant first, f64 as the u64 of its IEEE 754 binary64 bits), no
 * padding, no pointers:
 *
 *   header
 *     8 bytes  magic (FMU_MODEL_INFO.stateMagic: "ACLFIBER", "ACLKNEE1")
 *     u32      byte-order mark 0x01020304 (the bytes 04 03 02 01)
 *     u32      format version (2)
 *     f64      1.5, checks the binary64 layout of doubles
 *     u64      total size in bytes, checksum included
 *     u32      FMI version of the instance that wrote it (2 or 3; a state
 *              restores into either, the model and variables are the same)
 *     u32 L, then L bytes: the instantiation token (no terminating NUL)
 *   FMU level
 *     u32      FMI state: 1 instantiated, 2 initialization mode, 3 step mode,
 *              4 step discarded, 5 terminated
 *     f64      start time, f64 time (the current communication point)
 *   model
 *     u64 K, then K bytes: the adapter's section (its format is in the
 *              adapter: the parameters and inputs as set, and the state of
 *              the model if one is built and up to date)
 *   u64        FNV-1a 64 checksum of every byte before it
 *
 * Deserializing checks everything: sizes, magic, byte order, version, the
 * double layout, the checksum, the token (a state of another FMU is refused
 * by name), the FMI state and its consistency with the presence of a built
 * model, the times (check_times), and the adapter's section (fmu_model_state_check).
 * Setting a state then restores the section into the instance's model
 * (fmu_model_state_apply), which may rebuild it. */

#define FMU_STATE_VERSION    2u
#define FMU_STATE_BOM        UINT32_C(0x01020304)
#define FMU_STATE_OBJECT_TAG UINT32_C(0x41434C53)
#define FMU_STATE_MAX_TOKEN  1024u

/* The object behind an fmi2FMUstate / fmi3FMUState: the serialized bytes. */
typedef struct {
    uint32_t tag; /* FMU_STATE_OBJECT_TAG while alive */
    size_t size;
    unsigned char *bytes;
} FmuStateObject;

static const unsigned STATE_CODES[] = {ST_INSTANTIATED, ST_INIT, ST_STEP, ST_DISCARDED, ST_TERMINATED};
#define N_STATE_CODES (sizeof STATE_CODES / sizeof STATE_CODES[0])

static uint32_t state_code(unsigned st)
{
    uint32_t i;
    for (i = 0; i < N_STATE_CODES; i++)
        if (STATE_CODES[i] == st) return i + 1;
    return 0;
}

/* Writes the serialized state of in (counting only when w->buf is NULL). */
static int write_fmu_state(FmuInstance *in, AclStateWriter *w, size_t total, char *err, size_t errLen)
{
    const char *token = FMU_MODEL_INFO.token;
    size_t tokenLen = strlen(token), sectionStart;
    AclStateWriter count;
    acl_sw_bytes(w, FMU_MODEL_INFO.stateMagic, 8);
    acl_sw_u32(w, FMU_STATE_BOM);
    acl_sw_u32(w, FMU_STATE_VERSION);
    acl_sw_f64(w, 1.5);
    acl_sw_u64(w, (uint64_t)total);
    acl_sw_u32(w, in->version == FMU_FMI3 ? 3u : 2u);
    acl_sw_u32(w, (uint32_t)tokenLen);
    acl_sw_bytes(w, token, tokenLen);
    acl_sw_u32(w, state_code(in->state));
    acl_sw_f64(w, in->startTime);
    acl_sw_f64(w, in->time);
    acl_sw_init(&count, NULL, 0);
    if (fmu_model_state_write(in->model, &count, err, errLen)) return 1;
    acl_sw_u64(w, (uint64_t)count.pos);
    sectionStart = w->pos;
    if (fmu_model_state_write(in->model, w, err, errLen)) return 1;
    if (w->pos - sectionStart != count.pos) {
        snprintf(err, errLen, "internal error: the model's state section changed size");
        return 1;
    }
    acl_sw_u64(w, w->hash);
    return 0;
}

/* A state as read back. */
typedef struct {
    unsigned fmiState; /* ST_* */
    double startTime, time;
    const unsigned char *section; /* the adapter's, within the bytes */
    size_t sectionSize;
} DecodedState;

/* The times of a state are those an instance can have: within
 * FMU_MAX_TIME; in initialization mode the start time, after it not before
 * the start time (in 'instantiated' the time is not used yet). */
static int check_times(const DecodedState *d, char *err, size_t errLen)
{
    if (!(fabs(d->startTime) <= FMU_MAX_TIME && fabs(d->time) <= FMU_MAX_TIME)) {
        snprintf(err, errLen, "the start time %.17g or the time %.17g is beyond +-%g s", d->startTime, d->time,
                 FMU_MAX_TIME);
        return 1;
    }
    if (d->fmiState == ST_INIT && d->time != d->startTime) {
        snprintf(err, errLen, "a state in initialization mode at t = %.17g, not its start time %.17g", d->time,
                 d->startTime);
        return 1;
    }
    if (d->fmiState != ST_INSTANTIATED && d->fmiState != ST_INIT && d->time < d->startTime) {
        snprintf(err, errLen, "the time %.17g is before the start time %.17g", d->time, d->startTime);
        return 1;
    }
    return 0;
}

/* Checks a serialized state completely; returns nonzero with the reason. */
static int decode_state(const unsigned char *bytes, size_t size, DecodedState *d, char *err, size_t errLen)
{
    AclStateReader r;
    const unsigned char *p = NULL;
    const char *token = FMU_MODEL_INFO.token, *magic = FMU_MODEL_INFO.stateMagic;
    uint32_t bom = 0, version = 0, fmiVersion = 0, tokenLen = 0, code = 0;
    uint64_t total = 0, sectionSize = 0, checksum = 0;
    double check = 0.0;
    int hasModel = 0;
    char why[512];
    const size_t headerLen = 8 + 4 + 4 + 8 + 8;

    memset(d, 0, sizeof *d);
    if (!bytes) {
        snprintf(err, errLen, "no serialized state (NULL)");
        return 1;
    }
    acl_sr_init(&r, bytes, size, err, errLen);
    if (size < headerLen)
        return acl_sr_fail(&r, "%zu bytes are too short for a state of this FMU (header: %zu bytes)", size, headerLen);
    acl_sr_bytes(&r, &p, 8, "the magic");
    if (memcmp(p, magic, 8) != 0)
        return acl_sr_fail(&r, "not a state of this FMU (its first 8 bytes are not \"%.8s\")", magic);
    acl_sr_u32(&r, &bom, "the byte-order mark");
    if (bom != FMU_STATE_BOM)
        return acl_sr_fail(&r, "byte-order mark 0x%08lx, expected 0x%08lx: the state is corrupt", (unsigned long)bom,
                           (unsigned long)FMU_STATE_BOM);
    acl_sr_u32(&r, &version, "the format version");
    if (version != FMU_STATE_VERSION)
        return acl_sr_fail(&r, "state format version %lu, this FMU reads version %u", (unsigned long)version,
                           FMU_STATE_VERSION);
    acl_sr_f64(&r, &check, "the double check value");
    if (check != 1.5)
        return acl_sr_fail(&r,
                           "the double check value reads %.17g, not 1.5: doubles are laid out "
                           "differently on this platform, or the state is corrupt",
                           check);
    acl_sr_u64(&r, &total, "the total size");
    if (total != (uint64_t)size)
        return acl_sr_fail(&r,
                           total > (uint64_t)size ? "truncated: %zu bytes given, the state has %llu"
                                                  : "%zu bytes given, the state has %llu (trailing bytes)",
                           size, (unsigned long long)total);
    if (size < headerLen + 8) return acl_sr_fail(&r, "%zu bytes are too short for a state of this FMU", size);
    {
        size_t i;
        for (i = 0; i < 8; i++) checksum |= (uint64_t)bytes[size - 8 + i] << (8 * i);
        if (checksum != acl_fnv1a(ACL_FNV1A_INIT, bytes, size - 8))
            return acl_sr_fail(&r, "checksum mismatch: the state is corrupt");
        r.size = size - 8; /* the checksum is not part of what follows */
    }
    acl_sr_u32(&r, &fmiVersion, "the FMI version");
    if (!r.failed && fmiVersion != 2 && fmiVersion != 3)
        return acl_sr_fail(&r, "FMI version %lu (2 or 3)", (unsigned long)fmiVersion);
    acl_sr_u32(&r, &tokenLen, "the token length");
    if (!r.failed && tokenLen > FMU_STATE_MAX_TOKEN)
        return acl_sr_fail(&r, "token of %lu bytes (at most %u)", (unsigned long)tokenLen, FMU_STATE_MAX_TOKEN);
    if (acl_sr_bytes(&r, &p, tokenLen, "the instantiation token")) return 1;
    if (tokenLen != strlen(token) || memcmp(p, token, tokenLen) != 0) {
        char other[FMU_STATE_MAX_TOKEN + 1];
        size_t i;
        for (i = 0; i < tokenLen; i++) other[i] = p[i] >= 32 && p[i] < 127 ? (char)p[i] : '?';
        other[tokenLen] = '\0';
        return acl_sr_fail(&r,
                           "the state belongs to another FMU: instantiation token '%s', this "
                           "FMU has '%s'",
                           other, token);
    }
    acl_sr_u32(&r, &code, "the FMI state");
    if (!r.failed && (code < 1 || code > N_STATE_CODES))
        return acl_sr_fail(&r, "FMI state code %lu (1..%u)", (unsigned long)code, (unsigned)N_STATE_CODES);
    if (!r.failed) d->fmiState = STATE_CODES[code - 1];
    acl_sr_finite(&r, &d->startTime, 1, "the start time");
    acl_sr_finite(&r, &d->time, 1, "the time");
    acl_sr_u64(&r, &sectionSize, "the size of the model's section");
    if (r.failed) return 1;
    if (check_times(d, why, sizeof why)) return acl_sr_fail(&r, "%s", why);
    if (sectionSize != (uint64_t)(r.size - r.pos))
        return acl_sr_fail(&r, "the model's section has %llu bytes, %zu are left before the checksum",
                           (unsigned long long)sectionSize, r.size - r.pos);
    d->section = bytes + r.pos;
    d->sectionSize = (size_t)sectionSize;
    if (fmu_model_state_check(d->section, d->sectionSize, &hasModel, why, sizeof why))
        return acl_sr_fail(&r, "%s", why);
    if (!hasModel && d->fmiState != ST_INSTANTIATED && d->fmiState != ST_INIT)
        return acl_sr_fail(&r, "a state in '%s' without a model state", fmu_state_name(d->fmiState));
    if (hasModel && d->fmiState == ST_INSTANTIATED)
        return acl_sr_fail(&r, "a state in 'instantiated' with a model state");
    return 0;
}

/* The state object behind a state handle, or NULL (logged) if it is none. */
static FmuStateObject *state_object(FmuInstance *in, const char *fn, void *state)
{
    FmuStateObject *s = (FmuStateObject *)state;
    if (!s) {
        fmu_log(in, FMU_ERROR, "%s: the FMU state is NULL", fn);
        return NULL;
    }
    if (s->tag != FMU_STATE_OBJECT_TAG) {
        fmu_log(in, FMU_ERROR, "%s: not an FMU state of this FMU (or one already freed)", fn);
        return NULL;
    }
    return s;
}

/* The FMUstate argument of get, free and deserialize: nonzero (logged)
 * unless state is not NULL and *state is NULL or a state object. */
static int refuse_state_argument(FmuInstance *in, const char *fn, void **state)
{
    if (!state) {
        fmu_log(in, FMU_ERROR, "%s: the FMUstate argument is NULL", fn);
        return 1;
    }
    return *state && !state_object(in, fn, *state);
}

/* Checks serialized bytes (decode_state); nonzero (logged) if refused. */
static int refuse_bytes(FmuInstance *in, const char *fn, const unsigned char *bytes, size_t size, DecodedState *d)
{
    char err[1024];
    if (!decode_state(bytes, size, d, err, sizeof err)) return 0;
    fmu_log(in, FMU_ERROR, "%s: state refused: %s", fn, err);
    return 1;
}

static unsigned char *state_bytes(FmuInstance *in, const char *fn, size_t size)
{
    unsigned char *bytes = (unsigned char *)malloc(size);
    if (!bytes) fmu_log(in, FMU_ERROR, "%s: out of memory for a state of %zu bytes", fn, size);
    return bytes;
}

/* *state (an existing state object, reused, or NULL for a new one) gets the
 * bytes; takes ownership of bytes. */
static FmuStatus store_state(FmuInstance *in, const char *fn, void **state, unsigned char *bytes, size_t size)
{
    FmuStateObject *s = (FmuStateObject *)*state;
    if (s) {
        free(s->bytes);
    } else {
        s = (FmuStateObject *)calloc(1, sizeof *s);
        if (!s) {
            free(bytes);
            fmu_log(in, FMU_ERROR, "%s: out of memory", fn);
            return FMU_ERROR;
        }
        s->tag = FMU_STATE_OBJECT_TAG;
    }
    s->bytes = bytes;
    s->size = size;
    *state = s;
    return FMU_OK;
}

FmuStatus fmu_get_state(FmuInstance *in, const char *fn, void **state)
{
    char err[1024];
    AclStateWriter w;
    unsigned char *bytes;
    size_t size;
    if (fmu_illegal_call(in, FMU_CALL_STATE, fn) || refuse_state_argument(in, fn, state)) return FMU_ERROR;
    acl_sw_init(&w, NULL, 0);
    if (write_fmu_state(in, &w, 0, err, sizeof err)) {
        fmu_log(in, FMU_ERROR, "%s: %s", fn, err);
        return FMU_ERROR;
    }
    size = w.pos;
    bytes = state_bytes(in, fn, size);
    if (!bytes) return FMU_ERROR;
    acl_sw_init(&w, bytes, size);
    if (write_fmu_state(in, &w, size, err, sizeof err) || acl_sw_overflow(&w) || w.pos != size) {
        fmu_log(in, FMU_ERROR, "%s: %s", fn, err[0] ? err : "internal error: the state size changed");
        free(bytes);
        return FMU_ERROR;
    }
    return store_state(in, fn, state, bytes, size);
}

FmuStatus fmu_set_state(FmuInstance *in, const char *fn, void *state)
{
    DecodedState d;
    FmuStateObject *s;
    if (fmu_illegal_call(in, FMU_CALL_STATE, fn)) return FMU_ERROR;
    s = state_object(in, fn, state);
    if (!s || refuse_bytes(in, fn, s->bytes, s->size, &d)) return FMU_ERROR;
    if (fmu_model_state_apply(in->model, fn, d.section, d.sectionSize) != FMU_OK) return FMU_ERROR;
    in->startTime = d.startTime;
    in->time = d.time;
    in->state = d.fmiState;
    if (in->state == ST_DISCARDED && in->version == FMU_FMI3) {
        /* FMI 2's stepFailed: the model and time are as before the failed
         * step, which in FMI 3 (no such state: Discard stays in step mode)
         * is step mode */
        in->state = ST_STEP;
        fmu_log(in, FMU_OK,
                "%s: a state saved in FMI 2's 'step failed' restored as step mode at t = %g, as before "
                "the failed step",
                fn, in->time);
    }
    return FMU_OK;
}

FmuStatus fmu_free_state(FmuInstance *in, const char *fn, void **state)
{
    FmuStateObject *s;
    if (fmu_illegal_call(in, FMU_CALL_STATE, fn) || refuse_state_argument(in, fn, state)) return FMU_ERROR;
    s = (FmuStateObject *)*state;
    if (!s) return FMU_OK; /* nothing to free */
    s->tag = 0;
    free(s->bytes);
    free(s);
    *state = NULL;
    return FMU_OK;
}

FmuStatus fmu_serialized_state_size(FmuInstance *in, const char *fn, void *state, size_t *size)
{
    FmuStateObject *s;
    if (fmu_illegal_call(in, FMU_CALL_STATE, fn)) return FMU_ERROR;
    s = state_object(in, fn, state);
    if (!s) return FMU_ERROR;
    if (!size) {
        fmu_log(in, FMU_ERROR, "%s: size is NULL", fn);
        return FMU_ERROR;
    }
    *size = s->size;
    return FMU_OK;
}

FmuStatus fmu_serialize_state(FmuInstance *in, const char *fn, void *state, unsigned char *bytes, size_t size)
{
    FmuStateObject *s;
    if (fmu_illegal_call(in, FMU_CALL_STATE, fn)) return FMU_ERROR;
    s = state_object(in, fn, state);
    if (!s) return FMU_ERROR;
    if (!bytes || size < s->size) {
        fmu_log(in, FMU_ERROR, "%s: the buffer has %zu bytes, the state needs %zu", fn, bytes ? size : 0, s->size);
        return FMU_ERROR;
    }
    memcpy(bytes, s->bytes, s->size);
    return FMU_OK;
}

FmuStatus fmu_deserialize_state(FmuInstance *in, const char *fn, const unsigned char *bytes, size_t size, void **state)
{
    DecodedState d;
    unsigned char *copy;
    if (fmu_illegal_call(in, FMU_CALL_STATE, fn) || refuse_state_argument(in, fn, state) ||
        refuse_bytes(in, fn, bytes, size, &d))
        return FMU_ERROR;
    copy = state_bytes(in, fn, size);
    if (!copy) return FMU_ERROR;
    memcpy(copy, bytes, size);
    return store_state(in, fn, state, copy, size);
}
