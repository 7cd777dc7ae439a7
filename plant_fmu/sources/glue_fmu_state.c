/*
 * FMU states, for both FMI versions: a snapshot of everything in the
 * instance that evolves (mode, time, the model's variables, a discrete
 * model's memory among them), nothing of the host, and its serialisation.
 */
#include <stdlib.h>
#include <string.h>

#include "glue.h"

#define SNAPSHOT_MAGIC 0x46505453u /* "FPTS" */
#define SERIAL_VERSION 1u
#define TOKEN_LEN 64

/* What an FMU state holds: everything that evolves, nothing of the host. */
typedef struct {
    uint32_t magic;
    int interface;
    int mode;
    double time;
    ModelVariables mv;
} Snapshot;

/* Serialised layout: header then the snapshot's fields, native byte order. */
typedef struct {
    uint32_t magic;
    uint32_t version;
    uint32_t payload_size;
    int32_t interface;
    int32_t mode;
    char token[TOKEN_LEN];
} SerialHeader;
#define SERIAL_SIZE (sizeof(SerialHeader) + sizeof(double) + sizeof(ModelVariables))

static Snapshot *as_snapshot(Instance *inst, void *ptr, const char *fname)
{
    Snapshot *snap = (Snapshot *)ptr;
    if (!snap) {
        LOG_ERR(inst, "%s: the FMU state is a null pointer", fname);
        return NULL;
    }
    if (snap->magic != SNAPSHOT_MAGIC) {
        LOG_ERR(inst, "%s: the FMU state was not made by this FMU or was freed", fname);
        return NULL;
    }
    return snap;
}

/* The snapshot to write into: the importer's (`existing`, checked) or a new
 * one; NULL (logged) if `existing` is not a snapshot or memory ran out. */
static Snapshot *reuse_or_new(Instance *inst, void *existing, const char *fname)
{
    Snapshot *snap;
    if (existing) return as_snapshot(inst, existing, fname);
    snap = (Snapshot *)calloc(1, sizeof(Snapshot));
    if (!snap) LOG_ERR(inst, "%s: out of memory", fname);
    return snap;
}

Status glue_get_state(Instance *inst, void **state)
{
    Snapshot *snap;
    CHECK_INSTANCE(inst);
    CHECK_NOT_NULL(inst, state, "getFMUState");
    snap = reuse_or_new(inst, *state, "getFMUState");
    if (!snap) return ST_ERROR;
    snap->magic = SNAPSHOT_MAGIC;
    snap->interface = inst->interface;
    snap->mode = inst->mode;
    snap->time = inst->time;
    memcpy(&snap->mv, &inst->mv, sizeof snap->mv);
    *state = snap;
    return ST_OK;
}

Status glue_set_state(Instance *inst, void *state)
{
    Snapshot *snap;
    CHECK_INSTANCE(inst);
    snap = as_snapshot(inst, state, "setFMUState");
    if (!snap) return ST_ERROR;
    if (snap->interface != inst->interface) {
        LOG_ERR(inst, "setFMUState: the FMU state belongs to a %s instance",
                snap->interface == IF_CS ? "Co-Simulation" : "Model Exchange");
        return ST_ERROR;
    }
    inst->mode = snap->mode;
    inst->time = snap->time;
    memcpy(&inst->mv, &snap->mv, sizeof inst->mv);
    return ST_OK;
}

Status glue_free_state(Instance *inst, void **state)
{
    Snapshot *snap;
    CHECK_INSTANCE(inst);
    CHECK_NOT_NULL(inst, state, "freeFMUState");
    if (!*state) return ST_OK;
    snap = as_snapshot(inst, *state, "freeFMUState");
    if (!snap) return ST_ERROR;
    snap->magic = 0;
    free(snap);
    *state = NULL;
    return ST_OK;
}

Status glue_serialized_size(Instance *inst, void *state, size_t *size)
{
    CHECK_INSTANCE(inst);
    if (!as_snapshot(inst, state, "serializedFMUStateSize")) return ST_ERROR;
    CHECK_NOT_NULL(inst, size, "serializedFMUStateSize");
    *size = SERIAL_SIZE;
    return ST_OK;
}

Status glue_serialize(Instance *inst, void *state, unsigned char *buf, size_t size)
{
    Snapshot *snap;
    SerialHeader hdr;
    CHECK_INSTANCE(inst);
    snap = as_snapshot(inst, state, "serializeFMUState");
    if (!snap) return ST_ERROR;
    CHECK_NOT_NULL(inst, buf, "serializeFMUState");
    if (size < SERIAL_SIZE) {
        LOG_ERR(inst, "serializeFMUState: buffer of %lu bytes is smaller than the %lu needed",
                (unsigned long)size, (unsigned long)SERIAL_SIZE);
        return ST_ERROR;
    }
    memset(&hdr, 0, sizeof hdr);
    hdr.magic = SNAPSHOT_MAGIC;
    hdr.version = SERIAL_VERSION;
    hdr.payload_size = (uint32_t)(sizeof(double) + sizeof(ModelVariables));
    hdr.interface = snap->interface;
    hdr.mode = snap->mode;
    strncpy(hdr.token, MODEL_TOKEN, TOKEN_LEN - 1);
    memcpy(buf, &hdr, sizeof hdr);
    memcpy(buf + sizeof hdr, &snap->time, sizeof(double));
    memcpy(buf + sizeof hdr + sizeof(double), &snap->mv, sizeof(ModelVariables));
    return ST_OK;
}

Status glue_deserialize(Instance *inst, const unsigned char *buf, size_t size, void **state)
{
    SerialHeader hdr;
    Snapshot *snap;
    int mode_ok;
    CHECK_INSTANCE(inst);
    CHECK_NOT_NULL(inst, buf, "deserializeFMUState");
    CHECK_NOT_NULL(inst, state, "deserializeFMUState");
    if (size != SERIAL_SIZE) {
        LOG_ERR(inst, "deserializeFMUState: %lu bytes given, a serialised state of this FMU has %lu",
                (unsigned long)size, (unsigned long)SERIAL_SIZE);
        return ST_ERROR;
    }
    memcpy(&hdr, buf, sizeof hdr);
    hdr.token[TOKEN_LEN - 1] = '\0';
    mode_ok = hdr.mode > 0 && hdr.mode <= M_ERROR && (hdr.mode & (hdr.mode - 1)) == 0;
    if (hdr.magic != SNAPSHOT_MAGIC || hdr.version != SERIAL_VERSION
        || hdr.payload_size != sizeof(double) + sizeof(ModelVariables) || !mode_ok
        || (hdr.interface != IF_ME && hdr.interface != IF_CS)) {
        LOG_ERR(inst, "deserializeFMUState: the bytes are not a serialised state of this FMU");
        return ST_ERROR;
    }
    if (strcmp(hdr.token, MODEL_TOKEN) != 0) {
        LOG_ERR(inst, "deserializeFMUState: the state was serialised by another FMU (token %s)", hdr.token);
        return ST_ERROR;
    }
    snap = reuse_or_new(inst, *state, "deserializeFMUState");
    if (!snap) return ST_ERROR;
    snap->magic = SNAPSHOT_MAGIC;
    snap->interface = hdr.interface;
    snap->mode = hdr.mode;
    memcpy(&snap->time, buf + sizeof hdr, sizeof(double));
    memcpy(&snap->mv, buf + sizeof hdr + sizeof(double), sizeof(ModelVariables));
    *state = snap;
    return ST_OK;
}
