/* The FMU instance's life cycle and its state machine (fmu_instance.h).
 * The model behind it is reached through the adapter functions of
 * fmu_model.h. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "fmu_internal.h"
#include "number_text.h"

/* ------------------------------------------------------------------------ */
/* Which call is allowed in which state                                      */

static const unsigned ALLOWED[FMU_CALL_COUNT] = {
    [FMU_CALL_SET_DEBUG_LOGGING] = ST_ANY,
    [FMU_CALL_SETUP_EXPERIMENT] = ST_INSTANTIATED,
    [FMU_CALL_ENTER_INIT] = ST_INSTANTIATED,
    [FMU_CALL_EXIT_INIT] = ST_INIT,
    [FMU_CALL_DO_STEP] = ST_STEP,
    [FMU_CALL_TERMINATE] = ST_STEP | ST_DISCARDED,
    [FMU_CALL_RESET] = ST_ANY,
    [FMU_CALL_GET] = ST_INIT | ST_STEP | ST_DISCARDED | ST_TERMINATED,
    [FMU_CALL_SET] = ST_INSTANTIATED | ST_INIT | ST_STEP,
    [FMU_CALL_GET_STATUS] = ST_STEP | ST_DISCARDED | ST_TERMINATED,
    [FMU_CALL_STATE] = ST_ANY,
};

const char *fmu_state_name(unsigned st)
{
    switch (st) {
    case ST_INSTANTIATED: return "instantiated";
    case ST_INIT: return "initialization mode";
    case ST_STEP: return "step mode";
    case ST_DISCARDED: return "step discarded";
    case ST_TERMINATED: return "terminated";
    default: return "?";
    }
}

int fmu_illegal_call(FmuInstance *in, FmuCall call, const char *fn)
{
    if (!in) return 1;
    if (ALLOWED[call] & in->state) return 0;
    fmu_log(in, FMU_ERROR, "%s: illegal call sequence: not allowed in state '%s'", fn, fmu_state_name(in->state));
    return 1;
}

/* ------------------------------------------------------------------------ */
/* Life cycle                                                                */

FmuInstance *fmu_create(FmuVersion version, const char *instanceName, const char *token, const char *resource,
                        int loggingOn, const FmuLogger *logger)
{
    char err[1024];
    const char *fn = version == FMU_FMI2 ? "fmi2Instantiate" : "fmi3InstantiateCoSimulation";
    FmuInstance *in = (FmuInstance *)calloc(1, sizeof *in);
    if (!in) {
        if (logger && logger->fn) logger->fn(logger, FMU_FATAL, "logStatusFatal", "out of memory");
        return NULL;
    }
    in->version = version;
    in->logMask = loggingOn ? LOG_EVERYTHING : (LOG_ERROR | LOG_FATAL);
    in->name = fmu_strdup(instanceName && *instanceName ? instanceName : "?");
    if (logger) in->logger = *logger;
    in->logger.instanceName = in->name ? in->name : "?";
    in->state = ST_INSTANTIATED;
    if (!in->name) {
        fmu_log(in, FMU_FATAL, "%s: out of memory", fn);
        goto fail;
    }
    if (!instanceName || !*instanceName) {
        fmu_log(in, FMU_ERROR, "%s: the instance name must not be empty", fn);
        goto fail;
    }
    if (!token || strcmp(token, FMU_MODEL_INFO.token) != 0) {
        fmu_log(in, FMU_ERROR,
                "%s: wrong %s '%s', expected '%s': the model description does not belong "
                "to this binary",
                fn, version == FMU_FMI2 ? "GUID" : "instantiation token", token ? token : "(null)",
                FMU_MODEL_INFO.token);
        goto fail;
    }
    if (resource && *resource) {
        /* FMI 2: a file URI; FMI 3: an absolute native path.  Each version
         * also takes the other's form (importers mix them up): an absolute
         * path has no scheme, and no absolute path is a file URI. */
        in->resourceDir = fmu_resource_folder(resource, err, sizeof err);
        if (!in->resourceDir) {
            fmu_log(in, FMU_ERROR, "%s: %s", fn, err);
            goto fail;
        }
    }
    in->model = fmu_model_new(in);
    if (!in->model) {
        fmu_log(in, FMU_FATAL, "%s: out of memory", fn);
        goto fail;
    }
    fmu_log(in, FMU_OK, "%s: instantiated (resources: %s)", fn, in->resourceDir ? in->resourceDir : "none");
    return in;
fail:
    fmu_free(in);
    return NULL;
}

void fmu_free(FmuInstance *in)
{
    if (!in) return;
    fmu_model_free(in->model);
    free(in->resourceDir);
    free(in->name);
    free(in);
}

/* Nonzero (logged) if t cannot be a start time.  Checked before it is kept,
 * so that a refused call changes nothing and every state the instance writes
 * has a start time it accepts back. */
static int refuse_start_time(FmuInstance *in, const char *fn, double t)
{
    AclNumberText text;
    if (!isfinite(t)) {
        fmu_log(in, FMU_ERROR, "%s: the start time is not finite", fn);
        return 1;
    }
    if (fabs(t) > FMU_MAX_TIME) {
        fmu_log(in, FMU_ERROR, "%s: the start time %s is beyond +-%g s", fn,
                acl_number_text(t, copysign(FMU_MAX_TIME, t), &text), FMU_MAX_TIME);
        return 1;
    }
    return 0;
}

FmuStatus fmu_setup_experiment(FmuInstance *in, double startTime)
{
    const char *fn = "fmi2SetupExperiment";
    if (fmu_illegal_call(in, FMU_CALL_SETUP_EXPERIMENT, fn) || refuse_start_time(in, fn, startTime)) return FMU_ERROR;
    in->startTime = startTime;
    return FMU_OK;
}

FmuStatus fmu_enter_initialization(FmuInstance *in, int startTimeGiven, double startTime)
{
    const char *fn = FN(in, "EnterInitializationMode");
    const double start = startTimeGiven ? startTime : in ? in->startTime : 0.0;
    if (fmu_illegal_call(in, FMU_CALL_ENTER_INIT, fn) || refuse_start_time(in, fn, start)) return FMU_ERROR;
    in->startTime = in->time = start;
    in->state = ST_INIT;
    return FMU_OK;
}

FmuStatus fmu_exit_initialization(FmuInstance *in)
{
    const char *fn = FN(in, "ExitInitializationMode");
    if (fmu_illegal_call(in, FMU_CALL_EXIT_INIT, fn)) return FMU_ERROR;
    in->warned = 0;
    if (fmu_model_update(in->model, fn, 1) != FMU_OK) return FMU_ERROR;
    in->state = ST_STEP;
    return fmu_call_status(in);
}

FmuStatus fmu_do_step(FmuInstance *in, double t, double h)
{
    const char *fn = FN(in, "DoStep");
    char err[1024];
    if (fmu_illegal_call(in, FMU_CALL_DO_STEP, fn)) return FMU_ERROR;
    if (!(h > 0.0) || !isfinite(h)) {
        fmu_log(in, FMU_ERROR, "%s: the communication step size must be > 0, got %g", fn, h);
        return FMU_ERROR;
    }
    /* The FMU's time is the end of the last step; a master may differ by
     * round-off but must not skip or repeat an interval. */
    if (!isfinite(t) || fabs(t - in->time) > 1e-9 * fmax(1.0, fabs(in->time))) {
        fmu_log(in, FMU_ERROR, "%s: the current communication point %.17g is not the FMU's time %.17g", fn, t,
                in->time);
        return FMU_ERROR;
    }
    if (!(t + h <= FMU_MAX_TIME)) {
        AclNumberText end;
        fmu_log(in, FMU_ERROR, "%s: the step would end at t = %s, beyond %g s", fn,
                acl_number_text(t + h, FMU_MAX_TIME, &end), FMU_MAX_TIME);
        return FMU_ERROR;
    }
    err[0] = '\0';
    in->warned = 0;
    if (fmu_model_step(in->model, t, h, err, sizeof err) != 0) {
        /* The model's state is as before the call.  FMI 2 enters stepFailed
         * (a master rolls back with fmi2SetFMUstate); FMI 3 has no such
         * state: its Discard leaves the FMU as it was, in step mode, and the
         * importer may retry from lastSuccessfulTime with a shorter step. */
        if (in->version == FMU_FMI2) in->state = ST_DISCARDED;
        fmu_log(in, FMU_DISCARD,
                "%s: the step from t = %g to %g failed (the state at t = %g "
                "is kept): %s",
                fn, t, t + h, in->time, err);
        return FMU_DISCARD;
    }
    in->time = t + h;
    return fmu_call_status(in);
}

FmuStatus fmu_terminate(FmuInstance *in)
{
    const char *fn = FN(in, "Terminate");
    if (fmu_illegal_call(in, FMU_CALL_TERMINATE, fn)) return FMU_ERROR;
    in->state = ST_TERMINATED;
    return FMU_OK;
}

FmuStatus fmu_reset(FmuInstance *in)
{
    const char *fn = FN(in, "Reset");
    if (fmu_illegal_call(in, FMU_CALL_RESET, fn)) return FMU_ERROR;
    if (fmu_model_reset(in->model) != 0) {
        fmu_log(in, FMU_FATAL, "%s: out of memory", fn);
        return FMU_FATAL;
    }
    in->startTime = in->time = 0.0;
    in->state = ST_INSTANTIATED;
    return FMU_OK;
}

double fmu_time(const FmuInstance *in) { return in ? in->time : 0.0; }

int fmu_step_discarded(const FmuInstance *in) { return in && in->state == ST_DISCARDED; }
