/* FMI misuse through the C API of the built FMU binaries (issue 5): every
 * misuse returns an error status (or what the FMI standard asks for), logs
 * why through the importer's callback when there is an instance to log for,
 * and never crashes.  The binaries are loaded with dlopen() as an importer
 * does (fmi_load.h); the value references and tokens come from the
 * generated tables (acl_variables.h, knee_variables.h).
 *
 * ACLFiber, FMI 2 and FMI 3:
 *   - instantiation: NULL or empty instance name, NULL or wrong GUID /
 *     instantiation token, another interface (model exchange, scheduled
 *     execution, event mode), NULL callbacks or logger (the FMU then runs
 *     without logging), resource locations that are not a file URI or an
 *     absolute path (http://, relative paths, a host, bad escapes: refused at
 *     instantiation), none (NULL, "": refused at initialization unless the
 *     parameter `specimen` names one), a folder that does not exist (refused
 *     at initialization, naming the file);
 *   - a NULL instance given to every function;
 *   - NULL vr / value arrays with nvr > 0 (fine with nvr = 0), NULL strings,
 *     NULL FMU states and out-pointers, NULL categories;
 *   - unknown value references, a value reference inside an FMI 3 array,
 *     wrong types, nValues that do not match the arrays (FMI 3), a refused
 *     set that changes nothing;
 *   - calls in the wrong state: doStep before initialization, enter or
 *     exit initialization twice, parameters after initialization, inputs
 *     after terminate or (FMI 2) a discarded step, terminate twice, event and step
 *     mode functions; getters after terminate are allowed (FMI 2 and 3) and
 *     return the last values; reset goes back to instantiated;
 *   - bad step arguments (h <= 0, NaN, inf, a time that is not the FMU's);
 *   - FMI 3: a Boolean byte that is neither 0 nor 1, an Int64 enumeration
 *     beyond int (refused with the parameter's range).
 * ACLKnee, FMI 2 and FMI 3: the token, a NULL instance, unknown value
 * references, nValues, a parameter out of range, and a run without
 * resources.
 *
 * Usage: test_fmi_api scratch ACLFiber2.so ACLFiber3.so ACLKnee2.so ACLKnee3.so resources
 * (resources: a folder with the specimen.txt the FMU embeds, build/generated). */
#define _XOPEN_SOURCE 700

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "acl_variables.h"
#include "check.h"
#include "fmi_load.h"
#include "knee_variables.h"

#define OK      0
#define WARNING 1
#define DISCARD 2
#define ERROR   3
#define H       0.01

static const char *g_resources; /* native path of the resources */
static char *g_resourceUri;     /* and its file URI */
static char *g_resourcesCopy;
static char *g_straight; /* a specimen of straight fibers (write_straight_specimen) */

#define STRAIGHT_L 0.03 /* m, the length of its fibers */

/* A specimen of the compiled number of fibers, all straight (2 points, along
 * the femur z axis, STRAIGHT_L long, refStrain 0): exactly at rest at its
 * acquisition pose, the identity, whatever particlesPerFiber; the rest
 * lengths of the default specimen's curved strands are their splines'
 * lengths, so those are not quite at rest there and need Newton iterations
 * at the start pose.  Set through the `specimen` parameter (the embedded
 * specimen's `parameter` lines still give the defaults). */
static char *write_straight_specimen(const char *scratch)
{
    char *path = path_join(scratch, "aclfiber_test_straight_specimen.txt");
    FILE *f = path ? fopen(path, "w") : NULL;
    if (!f) {
        free(path);
        return NULL;
    }
    fprintf(f, "aclfiber-specimen 1\nname straight\nunits m\nfibers %d\n", ACL_N_FIBERS);
    for (int i = 0; i < ACL_N_FIBERS; i++) {
        double t = 2.0 * 3.14159265358979323846 * i / ACL_N_FIBERS, x = 0.003 * cos(t), y = 0.003 * sin(t);
        fprintf(f, "fiber S%d 2 0\n%.17g %.17g 0\n%.17g %.17g %.17g\n", i + 1, x, y, x, y, STRAIGHT_L);
    }
    fprintf(f, "end\n");
    if (fclose(f) != 0) {
        free(path);
        return NULL;
    }
    return path;
}

/* The whole ligament's force with the straight specimen pulled by d along
 * its fibers (every fiber straight, strain e = d / STRAIGHT_L): N fibers of
 * EA = scale stiffness L / N each, the linear law or Blankevoort's. */
static double straight_force(double d, double scale)
{
    double e = d / STRAIGHT_L, EA = scale * ACL_DEFAULT_stiffness * STRAIGHT_L / ACL_N_FIBERS,
           et = ACL_DEFAULT_transitionStrain;
    double f = ACL_DEFAULT_axialLaw == 1 ? EA * e : e < et ? EA * e * e / (2.0 * et) : EA * (e - 0.5 * et);
    return ACL_N_FIBERS * f;
}

/* REQUIRE for functions returning nothing */
#define REQUIRE_VOID(cond)                                                                                             \
    do {                                                                                                               \
        g_checks++;                                                                                                    \
        if (!(cond)) {                                                                                                 \
            check_failed(__FILE__, __LINE__, "check failed: " #cond "\n");                                             \
            return;                                                                                                    \
        }                                                                                                              \
    } while (0)

/* status of a call, and its log: an error (3) with `what` in the log */
#define EXPECT_STATUS(expected, call)                                                                                  \
    do {                                                                                                               \
        int st_ = (int)(call);                                                                                         \
        CHECK(st_ == (expected), "%s returned %d, expected %d", #call, st_, expected);                                 \
    } while (0)

#define EXPECT_ERROR(lg, what, call)                                                                                   \
    do {                                                                                                               \
        int st_;                                                                                                       \
        log_clear(lg);                                                                                                 \
        st_ = (int)(call);                                                                                             \
        CHECK(st_ == ERROR, "%s returned %d, expected Error", #call, st_);                                             \
        CHECK((lg)->n > 0 && (lg)->worst == ERROR && log_has(lg, what), "%s: the log lacks an error with '%s':\n%s",   \
              #call, what, (lg)->text);                                                                                \
    } while (0)

/* ------------------------------------------------------------------ */
/* FMI 2 */

static fmi2Component inst2(const Fmi2Api *a, const char *name, const char *uri, TestLog *lg, fmi2CallbackFunctions *cb)
{
    log_clear(lg);
    *cb = log2_functions(lg);
    return a->Instantiate(name, fmi2CoSimulation, ACL_INSTANTIATION_TOKEN, uri, cb, fmi2False, fmi2True);
}

static int init2(const Fmi2Api *a, fmi2Component c)
{
    return a->SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK ||
           a->EnterInitializationMode(c) != fmi2OK || a->ExitInitializationMode(c) != fmi2OK;
}

static double force2(const Fmi2Api *a, fmi2Component c)
{
    fmi2ValueReference vr = ACL_VR_ligament_force;
    fmi2Real f = NAN;
    return a->GetReal(c, &vr, 1, &f) == fmi2OK ? f : NAN;
}

static void fmi2_instantiation(const Fmi2Api *a)
{
    TestLog lg;
    fmi2CallbackFunctions cb;
    fmi2Component c;
    char *missing = file_uri("/nonexistent-aclfiber-test/resources");
    static const struct {
        const char *uri, *why;
    } BAD[] = {
        {"http://example.com/fmu/resources", "only file URIs"},
        {"ftp://example.com/resources", "only file URIs"},
        {"resources", "neither a file URI"},
        {"./fmu/resources", "neither a file URI"},
        {"file:resources", "not an absolute file URI"},
        {"file://server/share/resources", "no host or 'localhost'"},
        {"file:///tmp/a%zzb", "malformed percent-encoding"},
        {"file:///tmp/a%00b", "malformed percent-encoding"},
    };
    snprintf(g_ctx, sizeof g_ctx, "fmi2 instantiation");

    c = inst2(a, NULL, g_resourceUri, &lg, &cb);
    CHECK(c == NULL && log_has(&lg, "instance name must not be empty"), "NULL name: %s", lg.text);
    c = inst2(a, "", g_resourceUri, &lg, &cb);
    CHECK(c == NULL && log_has(&lg, "instance name must not be empty"), "empty name: %s", lg.text);

    log_clear(&lg);
    c = a->Instantiate("a", fmi2CoSimulation, NULL, g_resourceUri, &cb, fmi2False, fmi2False);
    CHECK(c == NULL && log_has(&lg, "wrong GUID '(null)'"), "NULL GUID: %s", lg.text);
    CHECK(strcmp(lg.name, "a") == 0, "the logger got instance name '%s'", lg.name);
    log_clear(&lg);
    c = a->Instantiate("a", fmi2CoSimulation, "{00000000-0000-0000-0000-000000000000}", g_resourceUri, &cb, fmi2False,
                       fmi2False);
    CHECK(c == NULL && log_has(&lg, "wrong GUID") && log_has(&lg, ACL_INSTANTIATION_TOKEN), "wrong GUID: %s", lg.text);
    log_clear(&lg);
    c = a->Instantiate("a", fmi2ModelExchange, ACL_INSTANTIATION_TOKEN, g_resourceUri, &cb, fmi2False, fmi2False);
    CHECK(c == NULL && log_has(&lg, "co-simulation only"), "model exchange: %s", lg.text);

    for (size_t i = 0; i < sizeof BAD / sizeof BAD[0]; i++) {
        c = inst2(a, "a", BAD[i].uri, &lg, &cb);
        CHECK(c == NULL, "resource location '%s' accepted", BAD[i].uri);
        CHECK(log_has(&lg, "resource location") && log_has(&lg, BAD[i].why) && log_has(&lg, BAD[i].uri),
              "'%s': the log lacks '%s':\n%s", BAD[i].uri, BAD[i].why, lg.text);
        if (c) a->FreeInstance(c);
    }

    /* no resources: refused at initialization, unless `specimen` is set */
    for (int k = 0; k < 2; k++) {
        fmi2ValueReference vr = ACL_VR_specimen;
        fmi2String spec = g_resources;
        c = inst2(a, "a", k ? "" : NULL, &lg, &cb);
        CHECK(c != NULL, "%s resource location refused: %s", k ? "empty" : "NULL", lg.text);
        if (!c) continue;
        EXPECT_STATUS(OK, a->SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
        EXPECT_STATUS(OK, a->EnterInitializationMode(c));
        EXPECT_ERROR(&lg, "no resource location was given", a->ExitInitializationMode(c));
        EXPECT_STATUS(OK, a->SetString(c, &vr, 1, &spec));
        EXPECT_STATUS(OK, a->ExitInitializationMode(c));
        CHECK(force2(a, c) > 0.0, "no force with the specimen parameter");
        a->FreeInstance(c);
    }

    /* a file URI to a folder that does not exist */
    c = inst2(a, "a", missing, &lg, &cb);
    CHECK(c != NULL, "missing folder refused at instantiation: %s", lg.text);
    if (c) {
        EXPECT_STATUS(OK, a->SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
        EXPECT_STATUS(OK, a->EnterInitializationMode(c));
        EXPECT_ERROR(&lg, "/nonexistent-aclfiber-test/resources/specimen.txt", a->ExitInitializationMode(c));
        CHECK(log_has(&lg, "cannot load the specimen"), "%s", lg.text);
        a->FreeInstance(c);
    }
    free(missing);

    /* NULL callbacks, or no logger: the FMU runs, without logging */
    for (int k = 0; k < 2; k++) {
        fmi2CallbackFunctions none;
        memset(&none, 0, sizeof none);
        c = a->Instantiate("quiet", fmi2CoSimulation, ACL_INSTANTIATION_TOKEN, g_resourceUri, k ? &none : NULL,
                           fmi2False, fmi2True);
        CHECK(c != NULL, "instantiation with %s failed", k ? "a NULL logger" : "NULL callbacks");
        if (!c) continue;
        EXPECT_STATUS(ERROR, a->DoStep(c, 0.0, H, fmi2True));
        CHECK(init2(a, c) == 0, "initialization without a logger failed");
        CHECK(force2(a, c) > 0.0, "no force");
        EXPECT_STATUS(ERROR, a->ExitInitializationMode(c));
        a->FreeInstance(c);
    }
    /* the wrong GUID without a logger */
    c = a->Instantiate("quiet", fmi2CoSimulation, "{x}", g_resourceUri, NULL, fmi2False, fmi2True);
    CHECK(c == NULL, "a wrong GUID accepted");
}

/* A NULL instance given to every function that takes one. */
static void fmi2_null_instance(const Fmi2Api *a)
{
    fmi2ValueReference vr = ACL_VR_stiffness;
    fmi2Real r = 1.0;
    fmi2Integer i = 1;
    fmi2Boolean b = fmi2True;
    fmi2String s = "x";
    fmi2FMUstate st = NULL;
    size_t size = 0;
    fmi2Byte bytes[16] = {0};
    fmi2Status status;
    const fmi2String cats[] = {"logAll"};
    snprintf(g_ctx, sizeof g_ctx, "fmi2 NULL instance");
    EXPECT_STATUS(ERROR, a->SetDebugLogging(NULL, fmi2True, 1, cats));
    EXPECT_STATUS(ERROR, a->SetupExperiment(NULL, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    EXPECT_STATUS(ERROR, a->EnterInitializationMode(NULL));
    EXPECT_STATUS(ERROR, a->ExitInitializationMode(NULL));
    EXPECT_STATUS(ERROR, a->Terminate(NULL));
    EXPECT_STATUS(ERROR, a->Reset(NULL));
    EXPECT_STATUS(ERROR, a->GetReal(NULL, &vr, 1, &r));
    EXPECT_STATUS(ERROR, a->GetInteger(NULL, &vr, 1, &i));
    EXPECT_STATUS(ERROR, a->GetBoolean(NULL, &vr, 1, &b));
    EXPECT_STATUS(ERROR, a->GetString(NULL, &vr, 1, &s));
    EXPECT_STATUS(ERROR, a->SetReal(NULL, &vr, 1, &r));
    EXPECT_STATUS(ERROR, a->SetInteger(NULL, &vr, 1, &i));
    EXPECT_STATUS(ERROR, a->SetBoolean(NULL, &vr, 1, &b));
    EXPECT_STATUS(ERROR, a->SetString(NULL, &vr, 1, &s));
    EXPECT_STATUS(ERROR, a->GetReal(NULL, NULL, 0, NULL));
    EXPECT_STATUS(ERROR, a->GetFMUstate(NULL, &st));
    EXPECT_STATUS(ERROR, a->SetFMUstate(NULL, st));
    EXPECT_STATUS(ERROR, a->FreeFMUstate(NULL, &st));
    EXPECT_STATUS(ERROR, a->SerializedFMUstateSize(NULL, st, &size));
    EXPECT_STATUS(ERROR, a->SerializeFMUstate(NULL, st, bytes, sizeof bytes));
    EXPECT_STATUS(ERROR, a->DeSerializeFMUstate(NULL, bytes, sizeof bytes, &st));
    EXPECT_STATUS(ERROR, a->GetDirectionalDerivative(NULL, &vr, 1, &vr, 1, &r, &r));
    EXPECT_STATUS(ERROR, a->SetRealInputDerivatives(NULL, &vr, 1, &i, &r));
    EXPECT_STATUS(ERROR, a->GetRealOutputDerivatives(NULL, &vr, 1, &i, &r));
    EXPECT_STATUS(ERROR, a->DoStep(NULL, 0.0, H, fmi2True));
    EXPECT_STATUS(ERROR, a->CancelStep(NULL));
    EXPECT_STATUS(ERROR, a->GetStatus(NULL, fmi2DoStepStatus, &status));
    EXPECT_STATUS(ERROR, a->GetRealStatus(NULL, fmi2LastSuccessfulTime, &r));
    EXPECT_STATUS(ERROR, a->GetIntegerStatus(NULL, fmi2DoStepStatus, &i));
    EXPECT_STATUS(ERROR, a->GetBooleanStatus(NULL, fmi2Terminated, &b));
    EXPECT_STATUS(ERROR, a->GetStringStatus(NULL, fmi2PendingStatus, &s));
    CHECK(st == NULL, "a state was made for a NULL instance");
    a->FreeInstance(NULL); /* nothing to free: must not crash */
}

/* NULL arrays and out-pointers, unknown value references, wrong types. */
static void fmi2_pointers_and_references(const Fmi2Api *a)
{
    TestLog lg;
    fmi2CallbackFunctions cb;
    fmi2Component c = inst2(a, "a", g_resourceUri, &lg, &cb);
    fmi2ValueReference vr = ACL_VR_stiffness, vrI = ACL_VR_particlesPerFiber, vrB = ACL_VR_geometryOutputs,
                       vrS = ACL_VR_specimen;
    fmi2ValueReference two[2] = {ACL_VR_stiffness, ACL_N_SCALARS};
    fmi2ValueReference unknown[] = {ACL_N_SCALARS, ACL_N_SCALARS + 1000u, 0xFFFFFFFFu};
    fmi2Real r = 0.0, r2[2] = {1e5, 1.0}, before = 0.0;
    fmi2Integer i = 0;
    fmi2Boolean b = 0;
    fmi2String s = NULL, nullString[1] = {NULL};
    fmi2FMUstate st = NULL, junk = NULL;
    unsigned char junkBytes[64];
    size_t size = 0;
    fmi2Status status;
    const fmi2String cats[] = {"logAll", NULL};
    snprintf(g_ctx, sizeof g_ctx, "fmi2 pointers");
    REQUIRE_VOID(c != NULL);
    EXPECT_STATUS(OK, a->SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    EXPECT_STATUS(OK, a->EnterInitializationMode(c));

    EXPECT_ERROR(&lg, "vr is NULL but nvr = 1", a->GetReal(c, NULL, 1, &r));
    EXPECT_ERROR(&lg, "values is NULL but nValues = 1", a->GetReal(c, &vr, 1, NULL));
    EXPECT_ERROR(&lg, "vr is NULL", a->GetInteger(c, NULL, 1, &i));
    EXPECT_ERROR(&lg, "values is NULL", a->GetInteger(c, &vrI, 1, NULL));
    EXPECT_ERROR(&lg, "vr is NULL", a->GetBoolean(c, NULL, 1, &b));
    EXPECT_ERROR(&lg, "values is NULL", a->GetBoolean(c, &vrB, 1, NULL));
    EXPECT_ERROR(&lg, "vr is NULL", a->GetString(c, NULL, 1, &s));
    EXPECT_ERROR(&lg, "values is NULL", a->GetString(c, &vrS, 1, NULL));
    EXPECT_ERROR(&lg, "vr is NULL", a->SetReal(c, NULL, 1, &r));
    EXPECT_ERROR(&lg, "values is NULL", a->SetReal(c, &vr, 1, NULL));
    EXPECT_ERROR(&lg, "vr is NULL", a->SetInteger(c, NULL, 1, &i));
    EXPECT_ERROR(&lg, "values is NULL", a->SetInteger(c, &vrI, 1, NULL));
    EXPECT_ERROR(&lg, "vr is NULL", a->SetBoolean(c, NULL, 1, &b));
    EXPECT_ERROR(&lg, "values is NULL", a->SetBoolean(c, &vrB, 1, NULL));
    EXPECT_ERROR(&lg, "vr is NULL", a->SetString(c, NULL, 1, &s));
    EXPECT_ERROR(&lg, "values is NULL", a->SetString(c, &vrS, 1, NULL));
    EXPECT_ERROR(&lg, "NULL string for 'specimen'", a->SetString(c, &vrS, 1, nullString));
    /* empty calls are fine */
    EXPECT_STATUS(OK, a->GetReal(c, NULL, 0, NULL));
    EXPECT_STATUS(OK, a->GetInteger(c, NULL, 0, NULL));
    EXPECT_STATUS(OK, a->GetBoolean(c, NULL, 0, NULL));
    EXPECT_STATUS(OK, a->GetString(c, NULL, 0, NULL));
    EXPECT_STATUS(OK, a->SetReal(c, NULL, 0, NULL));
    EXPECT_STATUS(OK, a->SetInteger(c, NULL, 0, NULL));
    EXPECT_STATUS(OK, a->SetBoolean(c, NULL, 0, NULL));
    EXPECT_STATUS(OK, a->SetString(c, NULL, 0, NULL));

    for (size_t k = 0; k < sizeof unknown / sizeof unknown[0]; k++) {
        EXPECT_ERROR(&lg, "unknown value reference", a->GetReal(c, &unknown[k], 1, &r));
        EXPECT_ERROR(&lg, "unknown value reference", a->SetReal(c, &unknown[k], 1, &r));
        EXPECT_ERROR(&lg, "unknown value reference", a->GetInteger(c, &unknown[k], 1, &i));
    }
    EXPECT_ERROR(&lg, "is of type Real", a->GetInteger(c, &vr, 1, &i));
    EXPECT_ERROR(&lg, "is of type Integer", a->GetReal(c, &vrI, 1, &r));
    EXPECT_ERROR(&lg, "is of type Boolean", a->SetInteger(c, &vrB, 1, &i));
    EXPECT_ERROR(&lg, "is of type String", a->GetReal(c, &vrS, 1, &r));
    /* a refused set changes nothing */
    EXPECT_STATUS(OK, a->GetReal(c, &vr, 1, &before));
    EXPECT_ERROR(&lg, "unknown value reference", a->SetReal(c, two, 2, r2));
    EXPECT_STATUS(OK, a->GetReal(c, &vr, 1, &r));
    CHECK(r == before, "stiffness changed by a refused set: %g -> %g", before, r);

    /* FMU states */
    EXPECT_ERROR(&lg, "FMUstate argument is NULL", a->GetFMUstate(c, NULL));
    EXPECT_ERROR(&lg, "FMU state is NULL", a->SetFMUstate(c, NULL));
    EXPECT_ERROR(&lg, "FMUstate argument is NULL", a->FreeFMUstate(c, NULL));
    EXPECT_STATUS(OK, a->FreeFMUstate(c, &st)); /* *state NULL: nothing to free */
    EXPECT_ERROR(&lg, "FMU state is NULL", a->SerializedFMUstateSize(c, NULL, &size));
    memset(junkBytes, 0x5a, sizeof junkBytes);
    junk = (fmi2FMUstate)junkBytes;
    EXPECT_ERROR(&lg, "not an FMU state of this FMU", a->SetFMUstate(c, junk));
    EXPECT_ERROR(&lg, "not an FMU state of this FMU", a->FreeFMUstate(c, &junk));
    EXPECT_STATUS(OK, a->GetFMUstate(c, &st));
    EXPECT_ERROR(&lg, "size is NULL", a->SerializedFMUstateSize(c, st, NULL));
    EXPECT_ERROR(&lg, "the buffer has 0 bytes", a->SerializeFMUstate(c, st, NULL, 100));
    EXPECT_ERROR(&lg, "no serialized state (NULL)", a->DeSerializeFMUstate(c, NULL, 100, &st));
    EXPECT_ERROR(&lg, "FMUstate argument is NULL",
                 a->DeSerializeFMUstate(c, (const fmi2Byte *)junkBytes, sizeof junkBytes, NULL));
    EXPECT_ERROR(&lg, "not a state of this FMU",
                 a->DeSerializeFMUstate(c, (const fmi2Byte *)junkBytes, sizeof junkBytes, &st));
    EXPECT_STATUS(OK, a->FreeFMUstate(c, &st));
    CHECK(st == NULL, "fmi2FreeFMUstate did not clear the state");

    /* directional derivatives and logging */
    {
        fmi2ValueReference out = ACL_VR_ligament_force, in = ACL_VR_tibia_r;
        fmi2Real seed = 1.0, sens = 0.0;
        EXPECT_ERROR(&lg, "NULL argument", a->GetDirectionalDerivative(c, NULL, 1, &in, 1, &seed, &sens));
        EXPECT_ERROR(&lg, "NULL argument", a->GetDirectionalDerivative(c, &out, 1, &in, 1, NULL, &sens));
        EXPECT_ERROR(&lg, "NULL argument", a->GetDirectionalDerivative(c, &out, 1, &in, 1, &seed, NULL));
        EXPECT_ERROR(&lg, "unknown value reference",
                     a->GetDirectionalDerivative(c, &out, 1, &unknown[0], 1, &seed, &sens));
    }
    EXPECT_ERROR(&lg, "categories is NULL", a->SetDebugLogging(c, fmi2True, 2, NULL));
    EXPECT_ERROR(&lg, "unknown log category '(null)'", a->SetDebugLogging(c, fmi2True, 2, cats));

    EXPECT_STATUS(OK, a->ExitInitializationMode(c));
    EXPECT_ERROR(&lg, "value is NULL", a->GetStatus(c, fmi2DoStepStatus, NULL));
    EXPECT_ERROR(&lg, "value is NULL", a->GetRealStatus(c, fmi2LastSuccessfulTime, NULL));
    EXPECT_ERROR(&lg, "value is NULL", a->GetIntegerStatus(c, fmi2DoStepStatus, NULL));
    EXPECT_ERROR(&lg, "value is NULL", a->GetBooleanStatus(c, fmi2Terminated, NULL));
    EXPECT_ERROR(&lg, "value is NULL", a->GetStringStatus(c, fmi2PendingStatus, NULL));
    EXPECT_STATUS(OK, a->GetStatus(c, fmi2DoStepStatus, &status));
    EXPECT_STATUS(DISCARD, a->GetStatus(c, fmi2PendingStatus, &status)); /* not available */
    EXPECT_STATUS(DISCARD, a->GetStatus(c, (fmi2StatusKind)12345, &status));
    EXPECT_STATUS(OK, a->Terminate(c));
    a->FreeInstance(c);
}

/* calls in the wrong state */
static void fmi2_state_machine(const Fmi2Api *a)
{
    TestLog lg;
    fmi2CallbackFunctions cb;
    fmi2Component c = inst2(a, "a", g_resourceUri, &lg, &cb);
    fmi2ValueReference par = ACL_VR_stiffness, parI = ACL_VR_particlesPerFiber, parS = ACL_VR_specimen,
                       in = ACL_VR_tibia_r, out = ACL_VR_ligament_force, it = ACL_VR_solver_iterations,
                       maxIt = ACL_VR_maxIterations;
    fmi2Real x = 1e5, f0 = 0.0, f1 = 0.0, t = 0.0, r = 0.001;
    fmi2Integer n = 10;
    fmi2Boolean b = fmi2False;
    fmi2String s = "x";
    fmi2Status status = fmi2Error;
    snprintf(g_ctx, sizeof g_ctx, "fmi2 states");
    REQUIRE_VOID(c != NULL);
    /* instantiated */
    EXPECT_ERROR(&lg, "illegal call sequence", a->DoStep(c, 0.0, H, fmi2True));
    EXPECT_ERROR(&lg, "illegal call sequence", a->ExitInitializationMode(c));
    EXPECT_ERROR(&lg, "illegal call sequence", a->Terminate(c));
    EXPECT_ERROR(&lg, "illegal call sequence", a->GetReal(c, &out, 1, &f0));
    EXPECT_ERROR(&lg, "illegal call sequence", a->GetStatus(c, fmi2DoStepStatus, &status));
    EXPECT_STATUS(OK, a->SetReal(c, &par, 1, &x)); /* parameters before initialization */
    x = 75000.0;
    EXPECT_STATUS(OK, a->SetReal(c, &par, 1, &x));
    EXPECT_STATUS(OK, a->SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    EXPECT_STATUS(OK, a->EnterInitializationMode(c));
    /* initialization mode */
    EXPECT_ERROR(&lg, "illegal call sequence", a->EnterInitializationMode(c));
    EXPECT_ERROR(&lg, "illegal call sequence", a->SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    EXPECT_ERROR(&lg, "illegal call sequence", a->DoStep(c, 0.0, H, fmi2True));
    EXPECT_ERROR(&lg, "illegal call sequence", a->Terminate(c));
    EXPECT_STATUS(OK, a->ExitInitializationMode(c));
    /* step mode */
    EXPECT_ERROR(&lg, "illegal call sequence", a->ExitInitializationMode(c));
    EXPECT_ERROR(&lg, "illegal call sequence", a->EnterInitializationMode(c));
    EXPECT_ERROR(&lg, "'stiffness' is a fixed parameter", a->SetReal(c, &par, 1, &x));
    EXPECT_ERROR(&lg, "'particlesPerFiber' is a fixed parameter", a->SetInteger(c, &parI, 1, &n));
    EXPECT_ERROR(&lg, "'specimen' is a fixed parameter", a->SetString(c, &parS, 1, &s));
    EXPECT_ERROR(&lg, "is an output", a->SetReal(c, &out, 1, &x));
    EXPECT_STATUS(OK, a->GetReal(c, &out, 1, &f0));
    EXPECT_STATUS(OK, a->SetReal(c, &in, 1, &r));
    EXPECT_ERROR(&lg, "must be > 0", a->DoStep(c, 0.0, 0.0, fmi2True));
    EXPECT_ERROR(&lg, "must be > 0", a->DoStep(c, 0.0, -H, fmi2True));
    EXPECT_ERROR(&lg, "must be > 0", a->DoStep(c, 0.0, NAN, fmi2True));
    EXPECT_ERROR(&lg, "must be > 0", a->DoStep(c, 0.0, INFINITY, fmi2True));
    EXPECT_ERROR(&lg, "is not the FMU's time", a->DoStep(c, NAN, H, fmi2True));
    EXPECT_ERROR(&lg, "is not the FMU's time", a->DoStep(c, 0.5, H, fmi2True));
    EXPECT_STATUS(OK, a->DoStep(c, 0.0, H, fmi2True)); /* the refusals changed nothing */
    EXPECT_STATUS(OK, a->GetReal(c, &out, 1, &f1));
    CHECK(f1 > f0, "the drawer did not stretch the ligament: %g -> %g", f0, f1);
    EXPECT_STATUS(OK, a->GetRealStatus(c, fmi2LastSuccessfulTime, &t));
    CHECK(t == H, "last successful time %g", t);
    EXPECT_STATUS(OK, a->Terminate(c));
    /* terminated: getters allowed (FMI 2.0 table of allowed calls), nothing else */
    EXPECT_ERROR(&lg, "illegal call sequence", a->Terminate(c));
    EXPECT_ERROR(&lg, "illegal call sequence", a->DoStep(c, H, H, fmi2True));
    EXPECT_ERROR(&lg, "illegal call sequence", a->SetReal(c, &in, 1, &r));
    EXPECT_ERROR(&lg, "illegal call sequence", a->ExitInitializationMode(c));
    EXPECT_ERROR(&lg, "illegal call sequence", a->EnterInitializationMode(c));
    f0 = 0.0;
    EXPECT_STATUS(OK, a->GetReal(c, &out, 1, &f0));
    CHECK(f0 == f1, "the force after terminate is %g, not the last step's %g", f0, f1);
    EXPECT_STATUS(OK, a->GetInteger(c, &it, 1, &n));
    EXPECT_STATUS(OK, a->GetString(c, &parS, 1, &s));
    EXPECT_STATUS(OK, a->GetBooleanStatus(c, fmi2Terminated, &b));
    /* reset: instantiated again, the defaults back */
    EXPECT_STATUS(OK, a->Reset(c));
    EXPECT_ERROR(&lg, "illegal call sequence", a->GetReal(c, &out, 1, &f0));
    CHECK(init2(a, c) == 0, "initialization after reset failed: %s", lg.text);
    EXPECT_STATUS(OK, a->GetReal(c, &par, 1, &x));
    CHECK(x == ACL_DEFAULT_stiffness, "stiffness %g after reset", x);

    /* a discarded step (FMI 2: stepFailed): only getters, status, state,
     * terminate and reset */
    EXPECT_STATUS(OK, a->Reset(c));
    EXPECT_STATUS(OK, a->SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    EXPECT_STATUS(OK, a->EnterInitializationMode(c));
    n = 1;
    EXPECT_STATUS(OK, a->SetInteger(c, &maxIt, 1, &n));
    {
        /* the paper's model, whose buckling one iteration cannot solve (with
         * the ground substance a compressed fiber lies at its anchors) */
        fmi2ValueReference mat = ACL_VR_matrixStiffness;
        fmi2Real zero = 0.0;
        EXPECT_STATUS(OK, a->SetReal(c, &mat, 1, &zero));
    }
    /* at rest at the start pose (no iteration needed): straight fibers */
    s = g_straight;
    EXPECT_STATUS(OK, a->SetString(c, &parS, 1, &s));
    EXPECT_STATUS(OK, a->ExitInitializationMode(c));
    EXPECT_STATUS(OK, a->GetReal(c, &out, 1, &f0));
    /* 3 mm of compression: the straight fibers buckle, which one Newton
     * iteration cannot solve (a shear of straight fibers would be: the
     * predictor keeps them straight along their new chords) */
    {
        fmi2ValueReference inZ = ACL_VR_tibia_r + 2;
        r = -0.003;
        EXPECT_STATUS(OK, a->SetReal(c, &inZ, 1, &r));
    }
    log_clear(&lg);
    EXPECT_STATUS(DISCARD, a->DoStep(c, 0.0, H, fmi2True));
    CHECK(lg.worst == DISCARD && log_has(&lg, "failed"), "discard not logged: %s", lg.text);
    EXPECT_STATUS(OK, a->GetReal(c, &out, 1, &f1));
    CHECK(f1 == f0, "a discarded step changed the force: %g -> %g", f0, f1);
    EXPECT_STATUS(OK, a->GetStatus(c, fmi2DoStepStatus, &status));
    CHECK(status == fmi2Discard, "fmi2GetStatus says %d", (int)status);
    EXPECT_ERROR(&lg, "illegal call sequence", a->SetReal(c, &in, 1, &r));
    EXPECT_ERROR(&lg, "illegal call sequence", a->DoStep(c, 0.0, H, fmi2True));
    EXPECT_STATUS(OK, a->Terminate(c));
    a->FreeInstance(c);
}

/* ------------------------------------------------------------------ */
/* FMI 3 */

static fmi3Instance inst3(const Fmi3Api *a, const char *name, const char *token, const char *res, TestLog *lg)
{
    log_clear(lg);
    return a->InstantiateCoSimulation(name, token, res, fmi3False, fmi3True, fmi3False, fmi3False, NULL, 0, lg,
                                      log3_callback, NULL);
}

static double force3(const Fmi3Api *a, fmi3Instance c)
{
    fmi3ValueReference vr = ACL_VR_ligament_force;
    fmi3Float64 f = NAN;
    return a->GetFloat64(c, &vr, 1, &f, 1) == fmi3OK ? f : NAN;
}

static void fmi3_instantiation(const Fmi3Api *a)
{
    TestLog lg;
    fmi3Instance c;
    char *uri = file_uri(g_resources);
    static const struct {
        const char *path, *why;
    } BAD[] = {
        {"http://example.com/fmu/resources/", "only file URIs"},
        {"resources/", "neither a file URI"},
        {"fmu/resources", "neither a file URI"},
        {"file://server/share/resources/", "no host or 'localhost'"},
    };
    snprintf(g_ctx, sizeof g_ctx, "fmi3 instantiation");
    c = inst3(a, NULL, ACL_INSTANTIATION_TOKEN, g_resources, &lg);
    CHECK(c == NULL && log_has(&lg, "instance name must not be empty"), "NULL name: %s", lg.text);
    c = inst3(a, "", ACL_INSTANTIATION_TOKEN, g_resources, &lg);
    CHECK(c == NULL && log_has(&lg, "instance name must not be empty"), "empty name: %s", lg.text);
    c = inst3(a, "a", NULL, g_resources, &lg);
    CHECK(c == NULL && log_has(&lg, "wrong instantiation token '(null)'"), "NULL token: %s", lg.text);
    c = inst3(a, "a", "{00000000-0000-0000-0000-000000000000}", g_resources, &lg);
    CHECK(c == NULL && log_has(&lg, "wrong instantiation token"), "wrong token: %s", lg.text);
    log_clear(&lg);
    c = a->InstantiateCoSimulation("a", ACL_INSTANTIATION_TOKEN, g_resources, fmi3False, fmi3True, fmi3True, fmi3False,
                                   NULL, 0, &lg, log3_callback, NULL);
    CHECK(c == NULL && log_has(&lg, "event mode is not supported"), "event mode: %s", lg.text);
    log_clear(&lg);
    c = a->InstantiateModelExchange("a", ACL_INSTANTIATION_TOKEN, g_resources, fmi3False, fmi3True, &lg, log3_callback);
    CHECK(c == NULL && log_has(&lg, "co-simulation only"), "model exchange: %s", lg.text);
    log_clear(&lg);
    c = a->InstantiateScheduledExecution("a", ACL_INSTANTIATION_TOKEN, g_resources, fmi3False, fmi3True, &lg,
                                         log3_callback, NULL, NULL, NULL);
    CHECK(c == NULL && log_has(&lg, "co-simulation only"), "scheduled execution: %s", lg.text);
    CHECK(a->InstantiateModelExchange("a", ACL_INSTANTIATION_TOKEN, NULL, 0, 0, NULL, NULL) == NULL,
          "model exchange without a logger");

    for (size_t i = 0; i < sizeof BAD / sizeof BAD[0]; i++) {
        c = inst3(a, "a", ACL_INSTANTIATION_TOKEN, BAD[i].path, &lg);
        CHECK(c == NULL, "resource path '%s' accepted", BAD[i].path);
        CHECK(log_has(&lg, BAD[i].why) && log_has(&lg, BAD[i].path), "'%s': the log lacks '%s':\n%s", BAD[i].path,
              BAD[i].why, lg.text);
        if (c) a->FreeInstance(c);
    }
    /* a native path with a trailing separator, and a file URI: both work */
    for (int k = 0; k < 2; k++) {
        char *path = path_join(g_resources, "");
        c = inst3(a, "a", ACL_INSTANTIATION_TOKEN, k ? uri : path, &lg);
        CHECK(c != NULL, "resource path '%s' refused: %s", k ? uri : path, lg.text);
        free(path);
        if (!c) continue;
        EXPECT_STATUS(OK, a->EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0));
        EXPECT_STATUS(OK, a->ExitInitializationMode(c));
        CHECK(force3(a, c) > 0.0, "no force");
        a->FreeInstance(c);
    }
    free(uri);
    /* none: the specimen parameter must name one */
    for (int k = 0; k < 2; k++) {
        fmi3ValueReference vr = ACL_VR_specimen;
        fmi3String spec = g_resources;
        c = inst3(a, "a", ACL_INSTANTIATION_TOKEN, k ? "" : NULL, &lg);
        CHECK(c != NULL, "no resources refused at instantiation: %s", lg.text);
        if (!c) continue;
        EXPECT_STATUS(OK, a->EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0));
        EXPECT_ERROR(&lg, "no resource location was given", a->ExitInitializationMode(c));
        EXPECT_STATUS(OK, a->SetString(c, &vr, 1, &spec, 1));
        EXPECT_STATUS(OK, a->ExitInitializationMode(c));
        a->FreeInstance(c);
    }
    c = inst3(a, "a", ACL_INSTANTIATION_TOKEN, "/nonexistent-aclfiber-test/resources/", &lg);
    CHECK(c != NULL, "a missing folder refused at instantiation: %s", lg.text);
    if (c) {
        EXPECT_STATUS(OK, a->EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0));
        EXPECT_ERROR(&lg, "/nonexistent-aclfiber-test/resources/specimen.txt", a->ExitInitializationMode(c));
        a->FreeInstance(c);
    }
    /* no logger */
    c = a->InstantiateCoSimulation("quiet", ACL_INSTANTIATION_TOKEN, g_resources, fmi3False, fmi3True, fmi3False,
                                   fmi3False, NULL, 0, NULL, NULL, NULL);
    CHECK(c != NULL, "instantiation without a logger failed");
    if (c) {
        EXPECT_STATUS(ERROR, a->DoStep(c, 0.0, H, fmi3True, NULL, NULL, NULL, NULL));
        EXPECT_STATUS(OK, a->EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0));
        EXPECT_STATUS(OK, a->ExitInitializationMode(c));
        a->FreeInstance(c);
    }
    c = a->InstantiateCoSimulation("quiet", "{x}", g_resources, fmi3False, fmi3True, fmi3False, fmi3False, NULL, 0,
                                   NULL, NULL, NULL);
    CHECK(c == NULL, "a wrong token accepted without a logger");
}

static void fmi3_null_instance(const Fmi3Api *a)
{
    fmi3ValueReference vr = ACL_VR_stiffness;
    fmi3Float64 r = 1.0;
    fmi3Float32 r32 = 1.0f;
    fmi3Int32 i = 1;
    fmi3Int64 i64 = 1;
    fmi3Boolean b = fmi3True, f1 = fmi3False, f2 = fmi3False, f3 = fmi3False, f4 = fmi3False, f5 = fmi3False;
    fmi3String s = "x";
    fmi3Binary bin = NULL;
    size_t binSize = 0, size = 0;
    fmi3Clock clock = fmi3False;
    fmi3FMUState st = NULL;
    fmi3Byte bytes[16] = {0};
    const fmi3String cats[] = {"logAll"};
    snprintf(g_ctx, sizeof g_ctx, "fmi3 NULL instance");
    EXPECT_STATUS(ERROR, a->SetDebugLogging(NULL, fmi3True, 1, cats));
    EXPECT_STATUS(ERROR, a->EnterInitializationMode(NULL, fmi3False, 0.0, 0.0, fmi3False, 0.0));
    EXPECT_STATUS(ERROR, a->ExitInitializationMode(NULL));
    EXPECT_STATUS(ERROR, a->EnterEventMode(NULL));
    EXPECT_STATUS(ERROR, a->Terminate(NULL));
    EXPECT_STATUS(ERROR, a->Reset(NULL));
    EXPECT_STATUS(ERROR, a->GetFloat32(NULL, &vr, 1, &r32, 1));
    EXPECT_STATUS(ERROR, a->GetFloat64(NULL, &vr, 1, &r, 1));
    EXPECT_STATUS(ERROR, a->GetInt32(NULL, &vr, 1, &i, 1));
    EXPECT_STATUS(ERROR, a->GetInt64(NULL, &vr, 1, &i64, 1));
    EXPECT_STATUS(ERROR, a->GetBoolean(NULL, &vr, 1, &b, 1));
    EXPECT_STATUS(ERROR, a->GetString(NULL, &vr, 1, &s, 1));
    EXPECT_STATUS(ERROR, a->GetBinary(NULL, &vr, 1, &binSize, &bin, 1));
    EXPECT_STATUS(ERROR, a->SetFloat32(NULL, &vr, 1, &r32, 1));
    EXPECT_STATUS(ERROR, a->SetFloat64(NULL, &vr, 1, &r, 1));
    EXPECT_STATUS(ERROR, a->SetInt32(NULL, &vr, 1, &i, 1));
    EXPECT_STATUS(ERROR, a->SetInt64(NULL, &vr, 1, &i64, 1));
    EXPECT_STATUS(ERROR, a->SetBoolean(NULL, &vr, 1, &b, 1));
    EXPECT_STATUS(ERROR, a->SetString(NULL, &vr, 1, &s, 1));
    EXPECT_STATUS(ERROR, a->SetBinary(NULL, &vr, 1, &binSize, (const fmi3Binary *)&bin, 1));
    EXPECT_STATUS(ERROR, a->GetClock(NULL, &vr, 1, &clock));
    EXPECT_STATUS(ERROR, a->GetNumberOfVariableDependencies(NULL, vr, &size));
    EXPECT_STATUS(ERROR, a->GetFMUState(NULL, &st));
    EXPECT_STATUS(ERROR, a->SetFMUState(NULL, st));
    EXPECT_STATUS(ERROR, a->FreeFMUState(NULL, &st));
    EXPECT_STATUS(ERROR, a->SerializedFMUStateSize(NULL, st, &size));
    EXPECT_STATUS(ERROR, a->SerializeFMUState(NULL, st, bytes, sizeof bytes));
    EXPECT_STATUS(ERROR, a->DeserializeFMUState(NULL, bytes, sizeof bytes, &st));
    EXPECT_STATUS(ERROR, a->GetDirectionalDerivative(NULL, &vr, 1, &vr, 1, &r, 1, &r, 1));
    EXPECT_STATUS(ERROR, a->EnterConfigurationMode(NULL));
    EXPECT_STATUS(ERROR, a->EnterStepMode(NULL));
    EXPECT_STATUS(ERROR, a->GetOutputDerivatives(NULL, &vr, 1, &i, &r, 1));
    EXPECT_STATUS(ERROR, a->DoStep(NULL, 0.0, H, fmi3True, &f1, &f2, &f3, &r));
    EXPECT_STATUS(ERROR, a->DoStep(NULL, 0.0, H, fmi3True, NULL, NULL, NULL, NULL));
    EXPECT_STATUS(ERROR, a->UpdateDiscreteStates(NULL, &f1, &f2, &f3, &f4, &f5, &r));
    EXPECT_STATUS(ERROR, a->GetNumberOfContinuousStates(NULL, &size));
    CHECK(st == NULL, "a state was made for a NULL instance");
    a->FreeInstance(NULL);
}

static void fmi3_values(const Fmi3Api *a)
{
    TestLog lg;
    fmi3Instance c = inst3(a, "a", ACL_INSTANTIATION_TOKEN, g_resources, &lg);
    fmi3ValueReference vrR = ACL_VR_tibia_R, vrr = ACL_VR_tibia_r, pose[2] = {ACL_VR_tibia_r, ACL_VR_tibia_R},
                       inside = ACL_VR_tibia_R + 1, unknown = ACL_N_VARIABLES + 1000u, vrStiff = ACL_VR_stiffness,
                       vrSolver = ACL_VR_solver, vrAxial = ACL_VR_axialLaw, vrPpf = ACL_VR_particlesPerFiber,
                       vrGeo = ACL_VR_geometryOutputs, vrSpec = ACL_VR_specimen,
                       withUnknown[2] = {ACL_VR_tibia_r, 0xFFFFFFFFu};
    fmi3Float64 v[16] = {0}, r3[3] = {0.001, 0.0, 0.0}, before[3] = {0}, after[3] = {0};
    fmi3Float32 f32[1] = {0};
    fmi3Int32 i32 = 0;
    fmi3Int64 i64 = 0;
    fmi3Boolean b = fmi3False;
    fmi3String s = NULL;
    fmi3Binary bin = NULL;
    size_t binSize = 0;
    unsigned char raw[sizeof(fmi3Boolean)];
    snprintf(g_ctx, sizeof g_ctx, "fmi3 values");
    REQUIRE_VOID(c != NULL);
    EXPECT_STATUS(OK, a->EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0));

    /* NULL arrays */
    EXPECT_ERROR(&lg, "vr is NULL but nvr = 1", a->GetFloat64(c, NULL, 1, v, 9));
    EXPECT_ERROR(&lg, "values is NULL but nValues = 9", a->GetFloat64(c, &vrR, 1, NULL, 9));
    EXPECT_ERROR(&lg, "vr is NULL", a->SetFloat64(c, NULL, 1, v, 9));
    EXPECT_ERROR(&lg, "values is NULL", a->SetFloat64(c, &vrR, 1, NULL, 9));
    EXPECT_ERROR(&lg, "values is NULL", a->GetInt32(c, &vrPpf, 1, NULL, 1));
    EXPECT_ERROR(&lg, "values is NULL", a->GetInt64(c, &vrSolver, 1, NULL, 1));
    EXPECT_ERROR(&lg, "values is NULL", a->GetBoolean(c, &vrGeo, 1, NULL, 1));
    EXPECT_ERROR(&lg, "values is NULL", a->SetString(c, &vrSpec, 1, NULL, 1));
    EXPECT_ERROR(&lg, "NULL string for 'specimen'", a->SetString(c, &vrSpec, 1, &s, 1));
    EXPECT_STATUS(OK, a->GetFloat64(c, NULL, 0, NULL, 0));
    EXPECT_STATUS(OK, a->SetFloat64(c, NULL, 0, NULL, 0));
    EXPECT_STATUS(OK, a->GetBinary(c, NULL, 0, NULL, NULL, 0));
    EXPECT_STATUS(OK, a->SetFloat32(c, NULL, 0, NULL, 0));

    /* nValues: the sum of the element counts */
    EXPECT_STATUS(OK, a->GetFloat64(c, &vrR, 1, v, 9));
    EXPECT_ERROR(&lg, "nValues = 8, but the value references have 9 elements", a->GetFloat64(c, &vrR, 1, v, 8));
    EXPECT_ERROR(&lg, "nValues = 10", a->GetFloat64(c, &vrR, 1, v, 10));
    EXPECT_ERROR(&lg, "nValues = 1", a->GetFloat64(c, &vrR, 1, v, 1));
    EXPECT_ERROR(&lg, "nValues = 0", a->GetFloat64(c, &vrR, 1, v, 0));
    EXPECT_ERROR(&lg, "nValues = 2, but the value references have 3", a->SetFloat64(c, &vrr, 1, r3, 2));
    EXPECT_ERROR(&lg, "nValues = 4", a->SetFloat64(c, &vrr, 1, v, 4));
    EXPECT_ERROR(&lg, "nValues = 3, but the value references have 0", a->GetFloat64(c, NULL, 0, v, 3));
    EXPECT_STATUS(OK, a->GetFloat64(c, pose, 2, v, 12));
    EXPECT_ERROR(&lg, "nValues = 11, but the value references have 12", a->GetFloat64(c, pose, 2, v, 11));
    EXPECT_ERROR(&lg, "nValues = 13", a->SetFloat64(c, pose, 2, v, 13));
    /* value references */
    EXPECT_ERROR(&lg, "unknown value reference", a->GetFloat64(c, &inside, 1, v, 1));
    EXPECT_ERROR(&lg, "unknown value reference", a->GetFloat64(c, &unknown, 1, v, 1));
    EXPECT_ERROR(&lg, "unknown value reference", a->SetFloat64(c, &unknown, 1, v, 1));
    EXPECT_ERROR(&lg, "is of type Float64", a->GetFloat32(c, &vrStiff, 1, f32, 1));
    EXPECT_ERROR(&lg, "is of type Float64", a->GetInt32(c, &vrStiff, 1, &i32, 1));
    EXPECT_ERROR(&lg, "is of type Enumeration", a->GetInt32(c, &vrSolver, 1, &i32, 1));
    EXPECT_ERROR(&lg, "is of type Int32", a->GetInt64(c, &vrPpf, 1, &i64, 1));
    EXPECT_ERROR(&lg, "is of type String", a->GetBinary(c, &vrSpec, 1, &binSize, &bin, 1));
    EXPECT_ERROR(&lg, "is of type Float64", a->SetBinary(c, &vrStiff, 1, &binSize, (const fmi3Binary *)&bin, 1));
    /* a refused set changes nothing */
    EXPECT_STATUS(OK, a->GetFloat64(c, &vrr, 1, before, 3));
    EXPECT_ERROR(&lg, "unknown value reference", a->SetFloat64(c, withUnknown, 2, v, 4));
    EXPECT_ERROR(&lg, "nValues", a->SetFloat64(c, pose, 2, r3, 3));
    EXPECT_STATUS(OK, a->GetFloat64(c, &vrr, 1, after, 3));
    CHECK(memcmp(before, after, sizeof before) == 0, "tibia.r changed by refused sets");
    /* Int64 enumerations beyond int: refused when set, with the range */
    i64 = INT64_C(1) << 40;
    EXPECT_ERROR(&lg, "value 1099511627776 for 'solver' is outside the accepted range [1, 4]",
                 a->SetInt64(c, &vrSolver, 1, &i64, 1));
    i64 = -(INT64_C(1) << 40);
    EXPECT_ERROR(&lg, "for 'axialLaw' is outside the accepted range [1, 2]", a->SetInt64(c, &vrAxial, 1, &i64, 1));
    EXPECT_STATUS(OK, a->GetInt64(c, &vrSolver, 1, &i64, 1));
    CHECK(i64 == ACL_DEFAULT_solver, "solver %lld after a refused set", (long long)i64);
    /* a Boolean that is neither 0 nor 1 (an importer's bug) is true */
    memset(raw, 0, sizeof raw);
    raw[0] = 2;
    EXPECT_STATUS(OK, a->SetBoolean(c, &vrGeo, 1, (const fmi3Boolean *)(const void *)raw, 1));
    EXPECT_STATUS(OK, a->GetBoolean(c, &vrGeo, 1, &b, 1));
    CHECK(b == fmi3True, "geometryOutputs reads %d", (int)b);
    /* an Int32 parameter far out: accepted when set, refused at initialization with its range */
    i32 = INT32_MAX;
    EXPECT_STATUS(OK, a->SetInt32(c, &vrPpf, 1, &i32, 1));
    EXPECT_ERROR(&lg, "particlesPerFiber = 2147483647 is outside the accepted range [2, 2560]",
                 a->ExitInitializationMode(c));
    i32 = 20;
    EXPECT_STATUS(OK, a->SetInt32(c, &vrPpf, 1, &i32, 1));
    EXPECT_STATUS(OK, a->ExitInitializationMode(c));
    CHECK(force3(a, c) > 0.0, "no force");
    EXPECT_STATUS(OK, a->Terminate(c));
    a->FreeInstance(c);
}

static void fmi3_state_machine(const Fmi3Api *a)
{
    TestLog lg;
    fmi3Instance c = inst3(a, "a", ACL_INSTANTIATION_TOKEN, g_resources, &lg);
    fmi3ValueReference par = ACL_VR_stiffness, solver = ACL_VR_solver, in = ACL_VR_tibia_r, out = ACL_VR_ligament_force,
                       maxIt = ACL_VR_maxIterations;
    fmi3Float64 x = 1e5, r3[3] = {0.001, 0.0, 0.0}, f0 = 0.0, f1 = 0.0, last = -1.0;
    fmi3Int64 e = 2;
    fmi3Int32 n = 1;
    fmi3Boolean ev = fmi3True, term = fmi3True, early = fmi3True, b1, b2, b3, b4, b5;
    snprintf(g_ctx, sizeof g_ctx, "fmi3 states");
    REQUIRE_VOID(c != NULL);
    EXPECT_ERROR(&lg, "illegal call sequence", a->DoStep(c, 0.0, H, fmi3True, &ev, &term, &early, &last));
    EXPECT_ERROR(&lg, "illegal call sequence", a->ExitInitializationMode(c));
    EXPECT_ERROR(&lg, "illegal call sequence", a->Terminate(c));
    EXPECT_ERROR(&lg, "illegal call sequence", a->GetFloat64(c, &out, 1, &f0, 1));
    EXPECT_ERROR(&lg, "not supported", a->EnterConfigurationMode(c));
    EXPECT_STATUS(OK, a->SetFloat64(c, &par, 1, &x, 1));
    EXPECT_ERROR(&lg, "the start time is not finite",
                 a->EnterInitializationMode(c, fmi3False, 0.0, NAN, fmi3False, 0.0));
    EXPECT_ERROR(&lg, "the start time 1e+10 is beyond +-1e+09 s",
                 a->EnterInitializationMode(c, fmi3False, 0.0, 1e10, fmi3False, 0.0));
    EXPECT_STATUS(OK, a->EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0));
    EXPECT_ERROR(&lg, "illegal call sequence", a->EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0));
    EXPECT_ERROR(&lg, "illegal call sequence", a->DoStep(c, 0.0, H, fmi3True, NULL, NULL, NULL, NULL));
    EXPECT_STATUS(OK, a->ExitInitializationMode(c));
    EXPECT_ERROR(&lg, "illegal call sequence", a->ExitInitializationMode(c));
    EXPECT_ERROR(&lg, "'stiffness' is a fixed parameter", a->SetFloat64(c, &par, 1, &x, 1));
    EXPECT_ERROR(&lg, "'solver' is a fixed parameter", a->SetInt64(c, &solver, 1, &e, 1));
    EXPECT_ERROR(&lg, "not supported", a->EnterEventMode(c));
    EXPECT_ERROR(&lg, "not supported", a->EnterStepMode(c));
    EXPECT_ERROR(&lg, "not supported", a->UpdateDiscreteStates(c, &b1, &b2, &b3, &b4, &b5, &x));
    EXPECT_STATUS(OK, a->GetFloat64(c, &out, 1, &f0, 1));
    EXPECT_STATUS(OK, a->SetFloat64(c, &in, 1, r3, 3));
    EXPECT_ERROR(&lg, "must be > 0", a->DoStep(c, 0.0, -H, fmi3True, &ev, &term, &early, &last));
    EXPECT_ERROR(&lg, "is not the FMU's time", a->DoStep(c, 1.0, H, fmi3True, &ev, &term, &early, &last));
    EXPECT_STATUS(OK, a->DoStep(c, 0.0, H, fmi3True, &ev, &term, &early, &last));
    CHECK(!ev && !term && !early && last == H, "doStep outputs %d %d %d %g", ev, term, early, last);
    EXPECT_STATUS(OK, a->DoStep(c, H, H, fmi3True, NULL, NULL, NULL, NULL)); /* NULL outputs tolerated */
    EXPECT_STATUS(OK, a->GetFloat64(c, &out, 1, &f1, 1));
    EXPECT_STATUS(OK, a->Terminate(c));
    EXPECT_ERROR(&lg, "illegal call sequence", a->Terminate(c));
    EXPECT_ERROR(&lg, "illegal call sequence", a->DoStep(c, 2 * H, H, fmi3True, NULL, NULL, NULL, NULL));
    EXPECT_ERROR(&lg, "illegal call sequence", a->SetFloat64(c, &in, 1, r3, 3));
    f0 = 0.0;
    EXPECT_STATUS(OK, a->GetFloat64(c, &out, 1, &f0, 1)); /* getters are allowed when terminated */
    CHECK(f0 == f1, "force after terminate %g, last step %g", f0, f1);
    EXPECT_STATUS(OK, a->Reset(c));
    EXPECT_ERROR(&lg, "illegal call sequence", a->GetFloat64(c, &out, 1, &f0, 1));
    /* a discarded step, from a start pose at rest (no iteration needed):
     * straight fibers */
    EXPECT_STATUS(OK, a->EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0));
    EXPECT_STATUS(OK, a->SetInt32(c, &maxIt, 1, &n, 1));
    {
        fmi3ValueReference mat = ACL_VR_matrixStiffness; /* the paper's model, as for FMI 2 */
        fmi3Float64 zero = 0.0;
        EXPECT_STATUS(OK, a->SetFloat64(c, &mat, 1, &zero, 1));
    }
    {
        fmi3ValueReference vSpec = ACL_VR_specimen;
        fmi3String spec = g_straight;
        EXPECT_STATUS(OK, a->SetString(c, &vSpec, 1, &spec, 1));
    }
    EXPECT_STATUS(OK, a->ExitInitializationMode(c));
    EXPECT_STATUS(OK, a->GetFloat64(c, &out, 1, &f0, 1));
    /* 3 mm of compression: the straight fibers buckle (see fmi2_state_machine) */
    r3[0] = 0.0, r3[1] = 0.0, r3[2] = -0.003;
    EXPECT_STATUS(OK, a->SetFloat64(c, &in, 1, r3, 3));
    EXPECT_STATUS(DISCARD, a->DoStep(c, 0.0, H, fmi3True, &ev, &term, &early, &last));
    CHECK(last == 0.0, "last successful time %g after a discarded step", last);
    CHECK(!term, "a discarded step asked to terminate (the state is kept)");
    EXPECT_STATUS(OK, a->GetFloat64(c, &out, 1, &f1, 1));
    CHECK(f0 == f1, "a discarded step changed the force");
    /* FMI 3 has no 'step failed': the FMU is in step mode as before, and a
     * shorter step to a nearer pose (the start pose: one Newton iteration is
     * all maxIterations allows) succeeds */
    r3[2] = 0.0;
    EXPECT_STATUS(OK, a->SetFloat64(c, &in, 1, r3, 3));
    EXPECT_STATUS(OK, a->DoStep(c, 0.0, H / 10, fmi3True, &ev, &term, &early, &last));
    CHECK(last == H / 10 && !term, "after the retry: last %g, terminate %d", last, (int)term);
    EXPECT_STATUS(OK, a->Terminate(c));
    a->FreeInstance(c);
}

/* ------------------------------------------------------------------ */
/* The tunable stiffnessScale: settable in step mode, taking effect at the
 * next doStep; a fixed parameter still is not.  The straight specimen pulled
 * by D along its fibers: every fiber straight and stretched by D, so the
 * ligament force is straight_force(D, scale), and linear in the scale. */

#define D 0.0015 /* m: strain 0.05 */

static void fmi2_tunable(const Fmi2Api *a)
{
    TestLog lg;
    fmi2CallbackFunctions cb;
    fmi2Component c = inst2(a, "tunable", g_resourceUri, &lg, &cb);
    fmi2ValueReference vScale = ACL_VR_stiffnessScale, vStiff = ACL_VR_stiffness, vSpec = ACL_VR_specimen,
                       vOut = ACL_VR_ligament_force, vK = ACL_VR_fiber_stiffness, vF = ACL_VR_fiber_force,
                       in = ACL_VR_tibia_r + 2;
    fmi2ValueReference vKs[ACL_N_FIBERS], vFs[ACL_N_FIBERS];
    fmi2Real d = D, f1 = 0.0, f = 0.0, scale = 0.0, x, K1[ACL_N_FIBERS], K[ACL_N_FIBERS], F1[ACL_N_FIBERS],
             F[ACL_N_FIBERS];
    fmi2String spec = g_straight;
    snprintf(g_ctx, sizeof g_ctx, "fmi2 tunable stiffnessScale");
    REQUIRE_VOID(c != NULL);
    for (int i = 0; i < ACL_N_FIBERS; i++) vKs[i] = vK + (unsigned)i, vFs[i] = vF + (unsigned)i;
    EXPECT_STATUS(OK, a->SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    EXPECT_STATUS(OK, a->EnterInitializationMode(c));
    EXPECT_STATUS(OK, a->SetString(c, &vSpec, 1, &spec));
    EXPECT_STATUS(OK, a->ExitInitializationMode(c));
    EXPECT_STATUS(OK, a->GetReal(c, &vScale, 1, &scale));
    CHECK(scale == ACL_DEFAULT_stiffnessScale && scale == 1.0, "stiffnessScale starts at %g", scale);
    EXPECT_STATUS(OK, a->SetReal(c, &in, 1, &d));
    EXPECT_STATUS(OK, a->DoStep(c, 0.0, H, fmi2True));
    EXPECT_STATUS(OK, a->GetReal(c, &vOut, 1, &f1));
    EXPECT_STATUS(OK, a->GetReal(c, vKs, ACL_N_FIBERS, K1));
    EXPECT_STATUS(OK, a->GetReal(c, vFs, ACL_N_FIBERS, F1));
    CHECK_CLOSE(f1, straight_force(D, 1.0), 1e-9, 0.0);
    for (int i = 0; i < ACL_N_FIBERS; i++)
        CHECK_CLOSE(K1[i], ACL_DEFAULT_stiffness * STRAIGHT_L / ACL_N_FIBERS, 1e-14, 0.0);

    /* set in step mode: accepted, read back, no effect before the next step */
    x = 2.5;
    EXPECT_STATUS(OK, a->SetReal(c, &vScale, 1, &x));
    EXPECT_STATUS(OK, a->GetReal(c, &vScale, 1, &scale));
    CHECK(scale == 2.5, "stiffnessScale reads %g after setting 2.5", scale);
    EXPECT_STATUS(OK, a->GetReal(c, &vOut, 1, &f));
    EXPECT_STATUS(OK, a->GetReal(c, vKs, ACL_N_FIBERS, K));
    CHECK(f == f1, "the force changed before the step: %.17g -> %.17g", f1, f);
    for (int i = 0; i < ACL_N_FIBERS; i++)
        CHECK(K[i] == K1[i], "fiber %d: fiber.stiffness changed before the step", i + 1);
    /* a fixed parameter still cannot be set */
    x = 1e5;
    EXPECT_ERROR(&lg, "'stiffness' is a fixed parameter", a->SetReal(c, &vStiff, 1, &x));
    /* the next step, to the same pose: every fiber's EA and force times 2.5 */
    EXPECT_STATUS(OK, a->DoStep(c, H, H, fmi2True));
    EXPECT_STATUS(OK, a->GetReal(c, &vOut, 1, &f));
    EXPECT_STATUS(OK, a->GetReal(c, vKs, ACL_N_FIBERS, K));
    EXPECT_STATUS(OK, a->GetReal(c, vFs, ACL_N_FIBERS, F));
    CHECK_CLOSE(f, 2.5 * f1, 1e-12, 0.0);
    CHECK_CLOSE(f, straight_force(D, 2.5), 1e-9, 0.0);
    for (int i = 0; i < ACL_N_FIBERS; i++) {
        CHECK_CLOSE(K[i], 2.5 * K1[i], 1e-15, 0.0);
        CHECK_CLOSE(F[i], 2.5 * F1[i], 1e-12, 0.0);
    }
    EXPECT_STATUS(OK, a->GetReal(c, &vStiff, 1, &x));
    CHECK(x == ACL_DEFAULT_stiffness, "stiffness %g: the refused set changed it", x);

    /* out of its range (0, 1e3]: the set is taken, the next step refuses it
     * (FMI 2: stepFailed) and the state is kept */
    x = -1.0;
    EXPECT_STATUS(OK, a->SetReal(c, &vScale, 1, &x));
    log_clear(&lg);
    EXPECT_STATUS(DISCARD, a->DoStep(c, 2 * H, H, fmi2True));
    CHECK(log_has(&lg, "stiffnessScale"), "the discard does not name stiffnessScale: %s", lg.text);
    EXPECT_STATUS(OK, a->GetReal(c, &vOut, 1, &x));
    CHECK(x == f, "a discarded step changed the force: %.17g -> %.17g", f, x);
    EXPECT_STATUS(OK, a->Terminate(c));
    x = 1.0;
    EXPECT_ERROR(&lg, "illegal call sequence", a->SetReal(c, &vScale, 1, &x)); /* terminated */
    /* reset: the default back */
    EXPECT_STATUS(OK, a->Reset(c));
    CHECK(init2(a, c) == 0, "initialization after reset failed: %s", lg.text);
    EXPECT_STATUS(OK, a->GetReal(c, &vScale, 1, &scale));
    CHECK(scale == 1.0, "stiffnessScale %g after reset", scale);
    EXPECT_STATUS(OK, a->Terminate(c));
    a->FreeInstance(c);
}

static void fmi3_tunable(const Fmi3Api *a)
{
    TestLog lg;
    fmi3Instance c = inst3(a, "tunable", ACL_INSTANTIATION_TOKEN, g_resources, &lg);
    fmi3ValueReference vScale = ACL_VR_stiffnessScale, vStiff = ACL_VR_stiffness, vSpec = ACL_VR_specimen,
                       vOut = ACL_VR_ligament_force, vK = ACL_VR_fiber_stiffness, vF = ACL_VR_fiber_force,
                       in = ACL_VR_tibia_r;
    fmi3Float64 r3[3] = {0.0, 0.0, D}, f1 = 0.0, f = 0.0, scale = 0.0, x, last = -1.0, K1[ACL_N_FIBERS],
                K[ACL_N_FIBERS], F1[ACL_N_FIBERS], F[ACL_N_FIBERS];
    fmi3Boolean ev, term, early;
    fmi3String spec = g_straight;
    snprintf(g_ctx, sizeof g_ctx, "fmi3 tunable stiffnessScale");
    REQUIRE_VOID(c != NULL);
    EXPECT_STATUS(OK, a->EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0));
    EXPECT_STATUS(OK, a->SetString(c, &vSpec, 1, &spec, 1));
    EXPECT_STATUS(OK, a->ExitInitializationMode(c));
    EXPECT_STATUS(OK, a->SetFloat64(c, &in, 1, r3, 3));
    EXPECT_STATUS(OK, a->DoStep(c, 0.0, H, fmi3True, &ev, &term, &early, &last));
    EXPECT_STATUS(OK, a->GetFloat64(c, &vOut, 1, &f1, 1));
    EXPECT_STATUS(OK, a->GetFloat64(c, &vK, 1, K1, ACL_N_FIBERS));
    EXPECT_STATUS(OK, a->GetFloat64(c, &vF, 1, F1, ACL_N_FIBERS));
    CHECK_CLOSE(f1, straight_force(D, 1.0), 1e-9, 0.0);

    x = 0.4;
    EXPECT_STATUS(OK, a->SetFloat64(c, &vScale, 1, &x, 1));
    EXPECT_STATUS(OK, a->GetFloat64(c, &vScale, 1, &scale, 1));
    CHECK(scale == 0.4, "stiffnessScale reads %g after setting 0.4", scale);
    EXPECT_STATUS(OK, a->GetFloat64(c, &vOut, 1, &f, 1));
    CHECK(f == f1, "the force changed before the step: %.17g -> %.17g", f1, f);
    x = 1e5;
    EXPECT_ERROR(&lg, "'stiffness' is a fixed parameter", a->SetFloat64(c, &vStiff, 1, &x, 1));
    EXPECT_STATUS(OK, a->DoStep(c, H, H, fmi3True, &ev, &term, &early, &last));
    EXPECT_STATUS(OK, a->GetFloat64(c, &vOut, 1, &f, 1));
    EXPECT_STATUS(OK, a->GetFloat64(c, &vK, 1, K, ACL_N_FIBERS));
    EXPECT_STATUS(OK, a->GetFloat64(c, &vF, 1, F, ACL_N_FIBERS));
    CHECK_CLOSE(f, 0.4 * f1, 1e-12, 0.0);
    CHECK_CLOSE(f, straight_force(D, 0.4), 1e-9, 0.0);
    for (int i = 0; i < ACL_N_FIBERS; i++) {
        CHECK_CLOSE(K[i], 0.4 * K1[i], 1e-15, 0.0);
        CHECK_CLOSE(F[i], 0.4 * F1[i], 1e-12, 0.0);
    }

    /* out of range: the step is discarded, the FMU stays in step mode with
     * its state; a valid scale then steps again */
    const fmi3Float64 bad[3] = {0.0, 1001.0, NAN};
    for (int i = 0; i < 3; i++) {
        x = bad[i];
        EXPECT_STATUS(OK, a->SetFloat64(c, &vScale, 1, &x, 1));
        log_clear(&lg);
        EXPECT_STATUS(DISCARD, a->DoStep(c, 2 * H, H, fmi3True, &ev, &term, &early, &last));
        CHECK(log_has(&lg, "stiffnessScale"), "scale %g: the discard does not name stiffnessScale: %s", bad[i],
              lg.text);
        CHECK(last == 2 * H && !term, "scale %g: last successful time %g, terminate %d", bad[i], last, (int)term);
        EXPECT_STATUS(OK, a->GetFloat64(c, &vOut, 1, &x, 1));
        CHECK(x == f, "scale %g: a discarded step changed the force: %.17g -> %.17g", bad[i], f, x);
    }
    x = 1.0;
    EXPECT_STATUS(OK, a->SetFloat64(c, &vScale, 1, &x, 1));
    EXPECT_STATUS(OK, a->DoStep(c, 2 * H, H, fmi3True, &ev, &term, &early, &last));
    EXPECT_STATUS(OK, a->GetFloat64(c, &vOut, 1, &f, 1));
    CHECK_CLOSE(f, f1, 1e-12, 0.0);
    EXPECT_STATUS(OK, a->Terminate(c));
    EXPECT_ERROR(&lg, "illegal call sequence", a->SetFloat64(c, &vScale, 1, &x, 1)); /* terminated */
    a->FreeInstance(c);
}

/* ------------------------------------------------------------------ */
/* The knee */

static void knee2(const Fmi2Api *a)
{
    TestLog lg;
    fmi2CallbackFunctions cb = log2_functions(&lg);
    fmi2Component c;
    fmi2ValueReference mass = KNEE_VR_mass, unknown = KNEE_N_SCALARS, flex = KNEE_VR_flexion;
    fmi2Real x = 0.0;
    snprintf(g_ctx, sizeof g_ctx, "knee fmi2");
    log_clear(&lg);
    c = a->Instantiate("k", fmi2CoSimulation, ACL_INSTANTIATION_TOKEN, NULL, &cb, fmi2False, fmi2True);
    CHECK(c == NULL && log_has(&lg, "wrong GUID"), "the ligament's GUID accepted by the knee: %s", lg.text);
    EXPECT_STATUS(ERROR, a->DoStep(NULL, 0.0, H, fmi2True));
    EXPECT_STATUS(ERROR, a->GetReal(NULL, &mass, 1, &x));
    a->FreeInstance(NULL);
    log_clear(&lg);
    c = a->Instantiate("k", fmi2CoSimulation, KNEE_INSTANTIATION_TOKEN, NULL, &cb, fmi2False, fmi2True);
    REQUIRE_VOID(c != NULL);
    EXPECT_ERROR(&lg, "illegal call sequence", a->DoStep(c, 0.0, H, fmi2True));
    EXPECT_STATUS(OK, a->SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    EXPECT_STATUS(OK, a->EnterInitializationMode(c));
    EXPECT_ERROR(&lg, "unknown value reference", a->GetReal(c, &unknown, 1, &x));
    EXPECT_ERROR(&lg, "vr is NULL", a->SetReal(c, NULL, 1, &x));
    x = 0.0;
    EXPECT_STATUS(OK, a->SetReal(c, &mass, 1, &x));
    EXPECT_ERROR(&lg, "parameter mass = 0 is outside the accepted range (0, 1000]", a->ExitInitializationMode(c));
    x = 2.0;
    EXPECT_STATUS(OK, a->SetReal(c, &mass, 1, &x));
    EXPECT_STATUS(OK, a->ExitInitializationMode(c)); /* no resources needed */
    EXPECT_ERROR(&lg, "fixed parameter", a->SetReal(c, &mass, 1, &x));
    x = 0.1;
    EXPECT_STATUS(OK, a->SetReal(c, &flex, 1, &x));
    EXPECT_STATUS(OK, a->DoStep(c, 0.0, H, fmi2True));
    EXPECT_STATUS(OK, a->Terminate(c));
    EXPECT_ERROR(&lg, "illegal call sequence", a->Terminate(c));
    a->FreeInstance(c);
}

static void knee3(const Fmi3Api *a)
{
    TestLog lg;
    fmi3Instance c;
    fmi3ValueReference mass = KNEE_VR_mass, loadF = KNEE_VR_load_F, inertia = KNEE_VR_inertia;
    fmi3Float64 v[4] = {0.0, 0.0, 0.0, 0.0}, m = NAN;
    snprintf(g_ctx, sizeof g_ctx, "knee fmi3");
    c = inst3(a, "k", ACL_INSTANTIATION_TOKEN, NULL, &lg);
    CHECK(c == NULL && log_has(&lg, "wrong instantiation token"), "%s", lg.text);
    EXPECT_STATUS(ERROR, a->GetFloat64(NULL, &mass, 1, v, 1));
    c = inst3(a, "k", KNEE_INSTANTIATION_TOKEN, NULL, &lg);
    REQUIRE_VOID(c != NULL);
    EXPECT_STATUS(OK, a->EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0));
    EXPECT_ERROR(&lg, "nValues = 2, but the value references have 3", a->SetFloat64(c, &loadF, 1, v, 2));
    EXPECT_ERROR(&lg, "nValues = 4", a->GetFloat64(c, &inertia, 1, v, 4));
    EXPECT_STATUS(OK, a->SetFloat64(c, &mass, 1, &m, 1));
    EXPECT_ERROR(&lg, "parameter mass = nan is outside the accepted range", a->ExitInitializationMode(c));
    m = 2.0;
    EXPECT_STATUS(OK, a->SetFloat64(c, &mass, 1, &m, 1));
    EXPECT_STATUS(OK, a->ExitInitializationMode(c));
    EXPECT_STATUS(OK, a->DoStep(c, 0.0, H, fmi3True, NULL, NULL, NULL, NULL));
    EXPECT_STATUS(OK, a->Terminate(c));
    a->FreeInstance(c);
}

int main(int argc, char **argv)
{
    Fmi2Api acl2, kn2;
    Fmi3Api acl3, kn3;
    if (argc < 7) {
        fprintf(stderr, "usage: %s scratch ACLFiber2.so ACLFiber3.so ACLKnee2.so ACLKnee3.so resources\n", argv[0]);
        return 2;
    }
    g_resourcesCopy = absolute_path(argv[6]);
    REQUIRE(g_resourcesCopy != NULL);
    g_resources = g_resourcesCopy;
    g_resourceUri = file_uri(g_resources);
    REQUIRE(g_resourceUri != NULL);
    g_straight = write_straight_specimen(argv[1]);
    REQUIRE(g_straight != NULL);
    REQUIRE(fmi2_load(&acl2, argv[2]) == 0);
    REQUIRE(fmi3_load(&acl3, argv[3]) == 0);
    REQUIRE(fmi2_load(&kn2, argv[4]) == 0);
    REQUIRE(fmi3_load(&kn3, argv[5]) == 0);
    CHECK(strcmp(acl2.GetVersion(), "2.0") == 0, "fmi2GetVersion: %s", acl2.GetVersion());
    CHECK(strcmp(acl2.GetTypesPlatform(), "default") == 0, "fmi2GetTypesPlatform");
    CHECK(strncmp(acl3.GetVersion(), "3.", 2) == 0, "fmi3GetVersion: %s", acl3.GetVersion());

    fmi2_instantiation(&acl2);
    fmi2_null_instance(&acl2);
    fmi2_pointers_and_references(&acl2);
    fmi2_state_machine(&acl2);
    fmi3_instantiation(&acl3);
    fmi3_null_instance(&acl3);
    fmi3_values(&acl3);
    fmi3_state_machine(&acl3);
    fmi2_tunable(&acl2);
    fmi3_tunable(&acl3);
    knee2(&kn2);
    knee3(&kn3);
    fmi2_null_instance(&kn2);
    fmi3_null_instance(&kn3);

    g_ctx[0] = '\0';
    fmi_unload(acl2.lib);
    fmi_unload(acl3.lib);
    fmi_unload(kn2.lib);
    fmi_unload(kn3.lib);
    remove(g_straight);
    free(g_straight);
    free(g_resourceUri);
    free(g_resourcesCopy);
    return check_finish();
}
