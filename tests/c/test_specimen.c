/* Unit tests of the specimen parser (fmu_src/core/specimen.c).
 * Usage: test_specimen [scratch-directory]   (default: current directory) */
#include "acl_specimen.h"

#include <locale.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "check.h"

#define ERRLEN 512

static int near(double a, double b, double tol) { return fabs(a - b) <= tol; }

static int is_zeroed(const AclSpecimen *s)
{
    AclSpecimen z;
    memset(&z, 0, sizeof z);
    return memcmp(s, &z, sizeof z) == 0;
}

/* ---------------------------------------------------------------- valid */

static const char VALID[] = "# a specimen for the tests\n"
                            "\n"
                            "aclfiber-specimen 1   # version\n"
                            "name test_spec-1.a\n"
                            "units mm\n"
                            "acquisition_pose 10 -20 30.5  0 -1 0  1 0 0  0 0 1\n"
                            "sensor_reference 1 2 3  1 0 0  0 1 0  0 0 1\n"
                            "parameter stiffness 1.5e5\n"
                            "parameter damping_2 -.5\n"
                            "fibers 2\n"
                            "fiber AM 3 0.02\n"
                            "\t 0 0 0\n"
                            "1.5 0 +2E1\n"
                            "  # a comment between points\n"
                            "2. -1 35\n"
                            "fiber PL-1 2 -0.05\n"
                            "5 5 5\n"
                            "5 5 10.5#no space before the comment\n"
                            "end\n"
                            "# trailing comment\n"
                            "\n";

static int test_valid(void)
{
    AclSpecimen s;
    char err[ERRLEN];
    const AclFiberData *f;
    REQUIRE(acl_specimen_parse(VALID, strlen(VALID), "valid.txt", &s, err, sizeof err) == 0);
    REQUIRE(err[0] == '\0');
    REQUIRE(strcmp(s.name, "test_spec-1.a") == 0);
    REQUIRE(s.nFibers == 2);
    REQUIRE(s.acquisitionPose[0] == 10 * 0.001);
    REQUIRE(s.acquisitionPose[1] == -20 * 0.001);
    REQUIRE(s.acquisitionPose[2] == 30.5 * 0.001);
    REQUIRE(s.acquisitionPose[3] == 0 && s.acquisitionPose[4] == -1 && s.acquisitionPose[5] == 0);
    REQUIRE(s.acquisitionPose[6] == 1 && s.acquisitionPose[7] == 0 && s.acquisitionPose[8] == 0);
    REQUIRE(s.acquisitionPose[9] == 0 && s.acquisitionPose[10] == 0 && s.acquisitionPose[11] == 1);
    f = &s.fibers[0];
    REQUIRE(strcmp(f->name, "AM") == 0);
    REQUIRE(f->nPoints == 3);
    REQUIRE(f->refStrain == 0.02);
    REQUIRE(f->points[0] == 0 && f->points[1] == 0 && f->points[2] == 0);
    REQUIRE(f->points[3] == 1.5 * 0.001 && f->points[4] == 0 && f->points[5] == 20 * 0.001);
    REQUIRE(f->points[6] == 2 * 0.001 && f->points[7] == -1 * 0.001 && f->points[8] == 35 * 0.001);
    REQUIRE(near(f->points[5], 0.02, 1e-17));
    f = &s.fibers[1];
    REQUIRE(strcmp(f->name, "PL-1") == 0);
    REQUIRE(f->nPoints == 2);
    REQUIRE(f->refStrain == -0.05);
    REQUIRE(f->points[3] == 5 * 0.001 && f->points[5] == 10.5 * 0.001);
    acl_specimen_free(&s);
    REQUIRE(is_zeroed(&s));
    acl_specimen_free(&s); /* twice is harmless */
    return 0;
}

/* Metres, CRLF line ends, no final newline, default identity pose, boundary
 * values that must be accepted. */
static int test_valid_boundaries(void)
{
    static const char text[] = "aclfiber-specimen 1\r\n"
                               "units m\r\n"
                               "name s\r\n"
                               "fibers 1\r\n"
                               "fiber A 3 0.999\r\n"
                               "0 0 0\r\n"
                               "2e-9 0 0\r\n" /* 2e-9 m from the previous point */
                               "0.5 0.5 0.5\r\n"
                               "end";
    static const char text2[] = "aclfiber-specimen 1\n"
                                "name x\nunits m\n"
                                "acquisition_pose 0 0 0  1 0 0  0 1 0  0 0 1.0000004\n" /* within 1e-6 */
                                "fibers 1\nfiber A 2 -0.899\n0 0 0\n0 0 1\nend\n";
    AclSpecimen s;
    char err[ERRLEN];
    int k;
    REQUIRE(acl_specimen_parse(text, strlen(text), "b.txt", &s, err, sizeof err) == 0);
    REQUIRE(strcmp(s.name, "s") == 0);
    REQUIRE(s.fibers[0].refStrain == 0.999);
    REQUIRE(s.fibers[0].points[3] == 2e-9);
    REQUIRE(s.fibers[0].points[8] == 0.5);
    for (k = 0; k < 12; k++) REQUIRE(s.acquisitionPose[k] == ((k == 3 || k == 7 || k == 11) ? 1.0 : 0.0));
    acl_specimen_free(&s);
    REQUIRE(acl_specimen_parse(text2, strlen(text2), "b2.txt", &s, err, sizeof err) == 0);
    REQUIRE(s.fibers[0].refStrain == -0.899);
    acl_specimen_free(&s);
    return 0;
}

/* 64 fibers, a 63-character name, a line of exactly 4096 characters. */
static int test_valid_limits(void)
{
    size_t cap = 200000, n = 0;
    char *t = (char *)malloc(cap);
    AclSpecimen s;
    char err[ERRLEN];
    int i, rc;
    REQUIRE(t != NULL);
    n += (size_t)sprintf(t + n, "aclfiber-specimen 1\nname %s\nunits mm\n",
                         "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_");
    n += (size_t)sprintf(t + n, "fibers %d\n", ACL_MAX_FIBERS);
    for (i = 0; i < ACL_MAX_FIBERS; i++) n += (size_t)sprintf(t + n, "fiber f%d 2 0\n0 0 %d\n1 0 %d\n", i, i, i);
    n += (size_t)sprintf(t + n, "end ");
    memset(t + n, ' ', 4096 - 5); /* "end" line of exactly 4096 bytes */
    n += 4096 - 5;
    t[n++] = '#';
    t[n++] = '\n';
    rc = acl_specimen_parse(t, n, "limits.txt", &s, err, sizeof err);
    if (rc != 0) fprintf(stderr, "%s\n", err);
    REQUIRE(rc == 0);
    REQUIRE(strlen(s.name) == 63);
    REQUIRE(s.nFibers == ACL_MAX_FIBERS);
    REQUIRE(strcmp(s.fibers[63].name, "f63") == 0);
    REQUIRE(s.fibers[63].points[5] == 63 * 0.001);
    acl_specimen_free(&s);
    free(t);
    return 0;
}

/* Numbers are read with the '.' decimal point whatever LC_NUMERIC the host
 * application has set (checked where a comma locale is installed). */
static int test_comma_locale(void)
{
    const char *names[] = {"de_DE.UTF-8", "de_DE.utf8", "fr_FR.UTF-8", "fr_FR.utf8", "de_DE", "German"};
    AclSpecimen s;
    char err[ERRLEN];
    size_t i;
    int rc;
    for (i = 0; i < sizeof names / sizeof names[0]; i++)
        if (setlocale(LC_NUMERIC, names[i]) != NULL && strcmp(localeconv()->decimal_point, ",") == 0) break;
    if (i == sizeof names / sizeof names[0]) {
        setlocale(LC_NUMERIC, "C");
        printf("test_specimen: no comma locale installed, locale test skipped\n");
        return 0;
    }
    rc = acl_specimen_parse(VALID, strlen(VALID), "valid.txt", &s, err, sizeof err);
    setlocale(LC_NUMERIC, "C");
    REQUIRE(rc == 0);
    REQUIRE(s.fibers[0].points[3] == 1.5 * 0.001 && s.fibers[1].points[5] == 10.5 * 0.001);
    acl_specimen_free(&s);
    return 0;
}

/* ------------------------------------------------------------- rejected */

typedef struct {
    const char *what;
    const char *text;
    int line;           /* expected line number in the message */
    const char *phrase; /* expected in the message (may be NULL) */
} BadCase;

/* Lines 1-3 */
#define HDR "aclfiber-specimen 1\nname s\nunits mm\n"
/* Lines 4-7 after HDR */
#define ONE "fibers 1\nfiber A 2 0\n0 0 0\n1 0 0\n"

static const BadCase BAD[] = {
    {"empty", "", 1, "empty"},
    {"only comments", "# nothing\n\n   # here\n", 3, "empty"},
    {"no header", "name s\nunits mm\n" ONE "end\n", 1, "aclfiber-specimen"},
    {"header not first", "# c\nunits mm\naclfiber-specimen 1\n", 2, "aclfiber-specimen"},
    {"wrong version", "aclfiber-specimen 2\nname s\n", 1, "version"},
    {"version 1.0", "aclfiber-specimen 1.0\n", 1, "version"},
    {"header token count", "aclfiber-specimen 1 x\n", 1, "aclfiber-specimen"},
    {"header alone", "aclfiber-specimen\n", 1, "aclfiber-specimen"},
    {"header case", "ACLFIBER-SPECIMEN 1\n", 1, "aclfiber-specimen"},
    {"duplicated header", HDR "aclfiber-specimen 1\n", 4, "duplicated"},
    {"unknown keyword", HDR "colour red\n" ONE "end\n", 4, "unknown keyword"},
    {"unknown keyword after fibers", HDR ONE "colour red\nend\n", 8, "unknown keyword"},
    {"keyword case", HDR "Fibers 1\n", 4, "unknown keyword"},
    {"duplicated name", HDR "name t\n" ONE "end\n", 4, "duplicated"},
    {"duplicated units", HDR "units m\n" ONE "end\n", 4, "duplicated"},
    {"duplicated acquisition_pose",
     HDR "acquisition_pose 0 0 0 1 0 0 0 1 0 0 0 1\nacquisition_pose 0 0 0 1 0 0 0 1 0 0 0 1\n", 5, "duplicated"},
    {"duplicated sensor_reference",
     HDR "sensor_reference 0 0 0 1 0 0 0 1 0 0 0 1\nsensor_reference 0 0 0 1 0 0 0 1 0 0 0 1\n", 5, "duplicated"},
    {"duplicated fibers", HDR ONE "fibers 1\n", 8, "fibers"},
    {"name after fibers", "aclfiber-specimen 1\nname s\nunits mm\nfibers 1\nname t\n", 5, "before"},
    {"parameter after fibers", HDR ONE "parameter k 1\nend\n", 8, "before"},
    {"name two tokens", "aclfiber-specimen 1\nname a b\n", 2, "takes 1 value"},
    {"name no token", "aclfiber-specimen 1\nname\n", 2, "takes 1 value"},
    {"name too long", "aclfiber-specimen 1\nname abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_x\n", 2,
     "name"},
    {"name bad character", "aclfiber-specimen 1\nname a/b\n", 2, "name"},
    {"units cm", "aclfiber-specimen 1\nname s\nunits cm\n", 3, "units"},
    {"units two tokens", "aclfiber-specimen 1\nname s\nunits mm m\n", 3, "takes 1 value"},
    {"missing name", "aclfiber-specimen 1\nunits mm\n" ONE "end\n", 3, "missing 'name'"},
    {"missing units", "aclfiber-specimen 1\nname s\n" ONE "end\n", 3, "missing 'units'"},
    {"pose 11 numbers", HDR "acquisition_pose 0 0 0 1 0 0 0 1 0 0 0\n", 4, "takes 12 values"},
    {"pose 13 numbers", HDR "acquisition_pose 0 0 0 1 0 0 0 1 0 0 0 1 0\n", 4, "takes 12 values"},
    {"pose not orthonormal", HDR "acquisition_pose 0 0 0 1 0 0 0 1 0 0 0 1.00001\n", 4, "orthonormal"},
    {"pose sheared", HDR "acquisition_pose 0 0 0 1 0.01 0 0 1 0 0 0 1\n", 4, "orthonormal"},
    {"pose reflection", HDR "acquisition_pose 0 0 0 1 0 0 0 1 0 0 0 -1\n", 4, "determinant"},
    {"pose nan", HDR "acquisition_pose nan 0 0 1 0 0 0 1 0 0 0 1\n", 4, "not a number"},
    {"sensor_reference bad rotation", HDR "sensor_reference 0 0 0 0 1 0 1 0 0 0 0 1\n", 4, "determinant"},
    {"sensor_reference token count", HDR "sensor_reference 0 0 0\n", 4, "takes 12 values"},
    {"parameter non-numeric", HDR "parameter k abc\n", 4, "not a number"},
    {"parameter partial number", HDR "parameter k 1.5x\n", 4, "not a number"},
    {"parameter nan", HDR "parameter k nan\n", 4, "not a number"},
    {"parameter inf", HDR "parameter k inf\n", 4, "not a number"},
    {"parameter overflow", HDR "parameter k 1e400\n", 4, "out of range"},
    {"parameter hex", HDR "parameter k 0x10\n", 4, "not a number"},
    {"parameter underscore", HDR "parameter k 1_000\n", 4, "not a number"},
    {"parameter lone dot", HDR "parameter k .\n", 4, "not a number"},
    {"parameter bare exponent", HDR "parameter k 1e\n", 4, "not a number"},
    {"parameter bad name", HDR "parameter 1k 1\n", 4, "parameter name"},
    {"parameter dotted name", HDR "parameter a.b 1\n", 4, "parameter name"},
    {"parameter duplicated", HDR "parameter k 1\nparameter j 2\nparameter k 3\n", 6, "duplicated"},
    {"parameter token count", HDR "parameter k\n", 4, "takes 2 values"},
    {"fibers 0", HDR "fibers 0\n", 4, "range"},
    {"fibers 65", HDR "fibers 65\n", 4, "range"},
    {"fibers huge", HDR "fibers 99999999999999999999999\n", 4, "range"},
    {"fibers word", HDR "fibers two\n", 4, "integer"},
    {"fibers signed", HDR "fibers +1\n", 4, "integer"},
    {"fibers token count", HDR "fibers 1 2\n", 4, "takes 1 value"},
    {"fiber before fibers", HDR "fiber A 2 0\n", 4, "before 'fibers'"},
    {"point before fibers", HDR "0 0 0\n", 4, "point outside"},
    {"point before fiber", HDR "fibers 1\n0 0 0\n", 5, "point outside"},
    {"fiber one point", HDR "fibers 1\nfiber A 1 0\n0 0 0\nend\n", 5, "range"},
    {"fiber zero points", HDR "fibers 1\nfiber A 0 0\nend\n", 5, "range"},
    {"fiber too many points", HDR "fibers 1\nfiber A 100001 0\n", 5, "range"},
    {"fiber points not integer", HDR "fibers 1\nfiber A 2.0 0\n", 5, "integer"},
    {"fiber strain 1", HDR "fibers 1\nfiber A 2 1\n", 5, "strain"},
    {"fiber strain -0.9", HDR "fibers 1\nfiber A 2 -0.9\n", 5, "strain"},
    {"fiber strain nan", HDR "fibers 1\nfiber A 2 NaN\n", 5, "not a number"},
    {"fiber token count", HDR "fibers 1\nfiber A 2\n", 5,
     "'fiber' takes NAME NPOINTS REFSTRAIN and optional KEY VALUE pairs (stiffness, transitionStrain, damping), "
     "got 2 values"},
    {"fiber bare name", HDR "fibers 1\nfiber A\n", 5,
     "optional KEY VALUE pairs (stiffness, transitionStrain, damping), got 1 values"},
    {"fiber bad name", HDR "fibers 1\nfiber A:B 2 0\n", 5, "fiber name"},
    {"duplicate fiber names", HDR "fibers 2\nfiber A 2 0\n0 0 0\n1 0 0\nfiber A 2 0\n0 0 0\n1 0 0\nend\n", 8,
     "duplicated fiber"},
    {"point two numbers", HDR "fibers 1\nfiber A 2 0\n0 0\n", 6, "3 coordinates"},
    {"point four numbers", HDR "fibers 1\nfiber A 2 0\n0 0 0\n1 0 0 0\n", 7, "3 coordinates"},
    {"point non-numeric", HDR "fibers 1\nfiber A 2 0\n0 0 0\n1 x 0\n", 7, "not a number"},
    {"point inf", HDR "fibers 1\nfiber A 2 0\n0 0 0\n1 inf 0\n", 7, "not a number"},
    {"point overflow", HDR "fibers 1\nfiber A 2 0\n0 0 0\n1 -1e999 0\n", 7, "out of range"},
    {"point comma decimal", HDR "fibers 1\nfiber A 2 0\n0 0 0\n1,5 0 0\n", 7, "not a number"},
    {"fewer points, next fiber", HDR "fibers 2\nfiber A 3 0\n0 0 0\n1 0 0\nfiber B 2 0\n0 0 0\n1 0 0\nend\n", 8,
     "fewer points"},
    {"fewer points, end", HDR "fibers 1\nfiber A 3 0\n0 0 0\n1 0 0\nend\n", 8, "fewer points"},
    {"more points", HDR ONE "2 0 0\nend\n", 8, "more points"},
    {"fewer fibers", HDR "fibers 2\nfiber A 2 0\n0 0 0\n1 0 0\nend\n", 8, "fewer fibers"},
    {"more fibers", HDR ONE "fiber B 2 0\n0 0 0\n1 0 0\nend\n", 8, "more fibers"},
    {"missing end", HDR ONE, 7, "missing 'end'"},
    {"missing end, comments after", HDR ONE "# x\n\n", 9, "missing 'end'"},
    {"truncated in points", HDR "fibers 1\nfiber A 3 0\n0 0 0\n1 0 0", 7, "missing 'end'"},
    {"end with value", HDR ONE "end 1\n", 8, "'end'"},
    {"end before fibers", HDR "end\n", 4, "missing 'fibers'"},
    {"content after end", HDR ONE "end\n# ok\n0 0 0\n", 10, "after 'end'"},
    {"second end", HDR ONE "end\nend\n", 9, "after 'end'"},
    {"coincident points (mm)", HDR "fibers 1\nfiber A 3 0\n0 0 0\n1 0 0\n1.0000001 0 0\nend\n", 8, "coincides"},
    {"coincident points (m)", "aclfiber-specimen 1\nname s\nunits m\nfibers 1\nfiber A 2 0\n0 0 0\n0 5e-10 0\nend\n", 7,
     "coincides"},
    {"identical points", HDR "fibers 1\nfiber A 2 0\n1 2 3\n1 2 3\nend\n", 7, "coincides"},
    {"carriage return inside a line", HDR "fibers 1\nfiber A 2 0\n0 0\r0 0\n1 0 0\nend\n", 6, "not a number"},
    {"form feed as separator", HDR "fibers 1\nfiber A 2 0\n0\f0 0\n", 6, "coordinates"},
    {"BOM",
     "\xef\xbb\xbf"
     "aclfiber-specimen 1\n",
     1, "aclfiber-specimen"},
    /* wrong units: the fiber lengths are a thousand times off (reported on
     * the fiber line, naming the units line) */
    {"numbers in mm under units m",
     "aclfiber-specimen 1\nname s\nunits m\nfibers 1\nfiber A 3 0\n0 0 0\n25 10 3\n30 12 4\nend\n", 5,
     "units of line 3 ('units m')"},
    {"numbers in m under units mm", HDR "fibers 1\nfiber A 3 0\n0 0 0\n0.01 0.02 0\n0.02 0.03 0.001\nend\n", 5,
     "units of line 3 ('units mm')"},
    {"second fiber in the wrong unit", HDR "fibers 2\nfiber A 2 0\n0 0 0\n20 0 0\nfiber B 2 0\n0 0 0\n0.02 0 0\nend\n",
     8, "fiber B: its points span 2e-05 m"},
    {"fiber longer than 1 m", "aclfiber-specimen 1\nname s\nunits m\nfibers 1\nfiber A 2 0\n0 0 0\n0 1.000001 0\nend\n",
     5, "outside 0.0001..1 m"},
    {"polyline shorter than 0.1 mm", HDR "fibers 1\nfiber A 3 0\n0 0 0\n0.04 0 0\n0.08 0 0\nend\n", 5, "outside"},
    {"coordinate differences overflow", HDR "fibers 1\nfiber A 2 0\n-1e308 0 0\n1e308 0 0\nend\n", 5, "span inf m"},
    /* truncated, and wrong counts, in more places */
    {"truncated in a point", HDR "fibers 1\nfiber A 2 0\n0 0 0\n1 0", 7, "3 coordinates"},
    {"truncated in a keyword", HDR ONE "en", 8, "unknown keyword 'en'"},
    {"truncated after fibers", HDR "fibers 2\n", 4, "missing 'end'"},
    {"truncated in the header", "aclfiber-specimen 1\nname s\n", 2, "missing 'end'"},
    {"truncated in the version", "aclfiber-specimen", 1, "aclfiber-specimen 1"},
    {"points declared, none given", HDR "fibers 1\nfiber A 3 0\nend\n", 6, "0 of 3"},
    {"fibers declared far beyond the file", HDR "fibers 64\nfiber A 100000 0\n0 0 0\n1 0 0\nend\n", 8,
     "fewer points than declared: 2 of 100000"},
    {"negative count", HDR "fibers -1\n", 4, "integer"},
    {"count in exponent form", HDR "fibers 1e1\n", 4, "integer"},
    /* non-numeric fields */
    {"reference strain a word", HDR "fibers 1\nfiber A 2 zero\n", 5, "reference strain: 'zero' is not a number"},
    {"coordinate with a unit", HDR "fibers 1\nfiber A 2 0\n0 0 0\n1mm 0 0\nend\n", 7, "x: '1mm' is not a number"},
    {"coordinate with a thousands separator", HDR "fibers 1\nfiber A 2 0\n0 0 0\n0 1,000 0\nend\n", 7,
     "y: '1,000' is not a number"},
    {"non-ASCII minus",
     HDR "fibers 1\nfiber A 2 0\n0 0 0\n0 0 \xe2\x88\x92"
         "1\nend\n",
     7, "z: '???1' is not a number"},
    {"pose entry not a number", HDR "acquisition_pose 0 0 0 1 0 0 0 1 0 0 0 one\n", 4, "R33: 'one' is not a number"},
    /* duplicated or coincident points */
    {"duplicated last point", HDR "fibers 1\nfiber A 3 0\n0 0 0\n1 0 0\n1 0 0\nend\n", 8, "point 3 coincides"},
    {"duplicated first point", HDR "fibers 1\nfiber A 3 0\n0 0 0\n0 0 0\n1 0 0\nend\n", 7, "point 2 coincides"},
    {"same point written differently", HDR "fibers 1\nfiber A 2 0\n1 0 0\n1.000e0 0 0\nend\n", 7, "coincides"},
    {"points 1e-9 mm apart", HDR "fibers 1\nfiber A 3 0\n0 0 0\n5 0 0\n5 0 1e-9\nend\n", 8, "closer than 1e-9 m"},
    /* optional fiber properties: KEY VALUE pairs after REFSTRAIN */
    {"fiber property odd count", HDR "fibers 1\nfiber A 2 0 stiffness\n", 5,
     "optional KEY VALUE pairs (stiffness, transitionStrain, damping), got 4 values"},
    {"fiber property odd count (3 pairs and a key)",
     HDR "fibers 1\nfiber A 2 0 stiffness 1 damping 1 transitionStrain 0.1 stiffness\n", 5, "got 10 values"},
    {"fiber property too many pairs",
     HDR "fibers 1\nfiber A 2 0 stiffness 1 damping 1 transitionStrain 0.1 stiffness 2\n", 5, "got 11 values"},
    {"fiber property unknown key", HDR "fibers 1\nfiber A 2 0 Stiffness 820\n", 5,
     "fiber A: unknown property 'Stiffness' (stiffness, transitionStrain or damping)"},
    {"fiber property unknown key after a known one", HDR "fibers 1\nfiber A 2 0 damping 1 mass 2\n", 5,
     "fiber A: unknown property 'mass'"},
    {"fiber property value as key", HDR "fibers 1\nfiber A 2 0 820 stiffness\n", 5, "unknown property '820'"},
    {"fiber property duplicated", HDR "fibers 1\nfiber A 2 0 stiffness 820 damping 1 stiffness 820\n", 5,
     "fiber A: duplicated property 'stiffness'"},
    {"fiber property duplicated damping", HDR "fibers 1\nfiber A 2 0 damping 1 damping 1\n", 5,
     "duplicated property 'damping'"},
    {"fiber stiffness 0", HDR "fibers 1\nfiber A 2 0 stiffness 0\n", 5, "fiber A: stiffness 0 is outside (0, 1e9]"},
    {"fiber stiffness negative", HDR "fibers 1\nfiber A 2 0 stiffness -820\n", 5, "stiffness -820 is outside (0, 1e9]"},
    {"fiber stiffness above 1e9", HDR "fibers 1\nfiber A 2 0 stiffness 1.000001e9\n", 5,
     "stiffness 1.000001e9 is outside (0, 1e9]"},
    {"fiber stiffness not a number", HDR "fibers 1\nfiber A 2 0 stiffness stiff\n", 5,
     "stiffness: 'stiff' is not a number"},
    {"fiber stiffness nan", HDR "fibers 1\nfiber A 2 0 stiffness nan\n", 5, "stiffness: 'nan' is not a number"},
    {"fiber stiffness overflow", HDR "fibers 1\nfiber A 2 0 stiffness 1e999\n", 5,
     "stiffness: '1e999' is out of range"},
    {"fiber transitionStrain 0", HDR "fibers 1\nfiber A 2 0 transitionStrain 0\n", 5,
     "fiber A: transitionStrain 0 is outside (0, 0.5]"},
    {"fiber transitionStrain above 0.5", HDR "fibers 1\nfiber A 2 0 transitionStrain 0.5000001\n", 5,
     "transitionStrain 0.5000001 is outside (0, 0.5]"},
    {"fiber damping negative", HDR "fibers 1\nfiber A 2 0 damping -1e-300\n", 5,
     "fiber A: damping -1e-300 is outside [0, 1e9]"},
    {"fiber damping above 1e9", HDR "fibers 1\nfiber A 2 0 damping 2e9\n", 5, "damping 2e9 is outside [0, 1e9]"},
    {"fiber property on the second fiber",
     HDR "fibers 2\nfiber A 2 0 stiffness 1\n0 0 0\n1 0 0\nfiber B 2 0 stiffness 1 stiffness 2\n", 8,
     "fiber B: duplicated property 'stiffness'"},
    /* 'trajectory NAME' header lines */
    {"trajectory no name", HDR "trajectory\n", 4, "'trajectory' takes 1 value (the trajectory name), got 0"},
    {"trajectory two names", HDR "trajectory a b\n", 4, "'trajectory' takes 1 value (the trajectory name), got 2"},
    {"trajectory bad name", HDR "trajectory passive/flexion\n", 4,
     "trajectory name 'passive/flexion': 1 to 63 characters from A-Z a-z 0-9 _ . - expected"},
    {"trajectory name too long", HDR "trajectory abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_x\n", 4,
     "trajectory name"},
    {"trajectory duplicated", HDR "trajectory a\ntrajectory b\ntrajectory a\n" ONE "end\n", 6,
     "duplicated trajectory 'a'"},
    {"trajectory after fibers", HDR ONE "trajectory a\nend\n", 8, "'trajectory' must come before the fibers"},
    {"trajectory case", HDR "Trajectory a\n", 4, "unknown keyword 'Trajectory'"},
    /* poses and fiber shapes no knee has (issue 13): reported at load, with the line */
    {"acquisition_pose far", HDR "acquisition_pose 1e300 0 0 1 0 0 0 1 0 0 0 1\n" ONE "end\n", 4,
     "acquisition_pose: its x = 1e+297 m is more than 1 m from the femur frame's origin"},
    {"acquisition_pose just beyond 1 m", HDR "acquisition_pose 0 0 -1000.0000000000001 1 0 0 0 1 0 0 0 1\n" ONE "end\n",
     4, "its z = -1.0000000000000002 m is more than 1 m"},
    {"sensor_reference far",
     "aclfiber-specimen 1\nname s\nsensor_reference 0 2 0 1 0 0 0 1 0 0 0 1\nunits m\n" ONE "end\n", 3,
     "sensor_reference: its y = 2 m is more than 1 m from the femur frame's origin: are the values in the "
     "units of line 4 ('units m')?"},
    {"closed loop", HDR "fibers 1\nfiber A 4 0\n0 0 0\n10 0 0\n10 10 0\n0 0 0\n", 5,
     "fiber A: its last point coincides with its first (a closed loop)"},
    {"folds back", HDR "fibers 1\nfiber Z 4 0\n0 0 0\n0 0 10\n1 0 5\n1 0 20\n", 5,
     "fiber Z: it folds back at point 2 (turns by 168.69"},
    {"folded in the plane", HDR "fibers 1\nfiber Z 5 0\n0 0 0\n10 0 1\n0 0 2\n10 0 3\n0 0 4\n", 5,
     "fiber Z: it folds back at point 2"},
    {"a square spiral, over twice its chord",
     HDR "fibers 1\nfiber S 6 0\n0 0 0\n10 0 0\n10 10 0\n0 10 0\n0 0 1\n10 0 1\n", 5,
     "fiber S: its points span 0.0500499 m, 4.98015 times the 0.0100499 m between its first and last"},
    {"a loop around", HDR "fibers 1\nfiber L 6 0\n0 0 0\n10 0 0\n17 7 0\n17 17 0\n10 24 0\n0 1 0\n", 5,
     "fiber L: it folds back at point 5"},
};

static int check_bad(const BadCase *c, const char *text, size_t len)
{
    AclSpecimen s;
    char err[ERRLEN], want[64];
    memset(&s, 0xab, sizeof s);
    strcpy(err, "untouched");
    if (acl_specimen_parse(text, len, "bad.txt", &s, err, sizeof err) == 0) {
        fprintf(stderr, "case '%s': accepted\n", c->what);
        acl_specimen_free(&s);
        return 1;
    }
    if (!is_zeroed(&s)) {
        fprintf(stderr, "case '%s': output not zeroed on failure\n", c->what);
        return 1;
    }
    sprintf(want, "bad.txt:%d: ", c->line);
    if (strncmp(err, want, strlen(want)) != 0 || (c->phrase != NULL && strstr(err, c->phrase) == NULL)) {
        fprintf(stderr, "case '%s': message \"%s\", expected \"%s...%s...\"\n", c->what, err, want,
                c->phrase != NULL ? c->phrase : "");
        return 1;
    }
    return 0;
}

static int test_bad_cases(void)
{
    size_t i;
    int failures = 0;
    for (i = 0; i < sizeof BAD / sizeof BAD[0]; i++) failures += check_bad(&BAD[i], BAD[i].text, strlen(BAD[i].text));
    REQUIRE(failures == 0);
    return 0;
}

static int test_nul_byte(void)
{
    static const char text[] = HDR "fibers 1\nfiber A 2 0\n0 0 0 # x\0y\n1 0 0\nend\n";
    const BadCase c = {"NUL byte in a comment", NULL, 6, "NUL"};
    REQUIRE(check_bad(&c, text, sizeof text - 1) == 0);
    return 0;
}

static int test_long_line(void)
{
    size_t n = 0;
    char *t = (char *)malloc(8192);
    const BadCase c = {"line of 4097 bytes", NULL, 4, "longer than 4096"};
    const BadCase c2 = {"line of 4097 bytes + CR", NULL, 4, "longer than 4096"};
    REQUIRE(t != NULL);
    memcpy(t, HDR, strlen(HDR));
    n = strlen(HDR);
    t[n++] = '#';
    memset(t + n, 'x', 4096);
    n += 4096;
    t[n++] = '\n';
    REQUIRE(check_bad(&c, t, n) == 0);
    /* the same line with a CR: still 4097 bytes without the CR */
    t[n - 1] = '\r';
    t[n++] = '\n';
    REQUIRE(check_bad(&c2, t, n) == 0);
    free(t);
    return 0;
}

/* What the plausibility, coincidence and shape rules must let through:
 * lengths just inside 0.1 mm..1 m (the polyline, not the chord, counts),
 * points that repeat non-consecutively (a square loop, turning by 90 deg, the
 * most accepted, at each corner), fibers that share an insertion, and a fiber
 * of the largest point count. */
static int test_accepted_edges(void)
{
    static const char *ok[] = {
        "aclfiber-specimen 1\nname s\nunits m\nfibers 1\nfiber A 2 0\n0 0 0\n0 0.999999 0\nend\n",
        HDR "fibers 1\nfiber A 2 0\n0 0 0\n0.10001 0 0\nend\n",
        /* chord 0.09 mm, polyline 0.12 mm */
        HDR "fibers 1\nfiber A 3 0\n0 0 0\n0.045 0.04 0\n0.09 0 0\nend\n",
        /* a square loop back to the femoral insertion, then on */
        HDR "fibers 1\nfiber A 6 0\n0 0 0\n5 0 0\n5 5 0\n0 5 0\n0 0 0\n0 -20 0\nend\n",
        /* B starts where A starts, C where A ends */
        HDR "fibers 3\nfiber A 2 0\n0 0 0\n0 -20 0\nfiber B 2 0\n0 0 0\n1 -20 0\n"
            "fiber C 2 0\n0 -20 0\n2 -20 5\nend\n",
    };
    AclSpecimen s;
    char err[ERRLEN], *t;
    size_t i, n = 0, cap = 40 * (size_t)ACL_MAX_POINTS + 200;
    int rc;
    for (i = 0; i < sizeof ok / sizeof ok[0]; i++) {
        rc = acl_specimen_parse(ok[i], strlen(ok[i]), "ok.txt", &s, err, sizeof err);
        if (rc != 0) fprintf(stderr, "accepted case %zu: %s\n", i, err);
        REQUIRE(rc == 0);
        acl_specimen_free(&s);
    }
    /* ACL_MAX_POINTS points 1 micrometre apart: 0.1 m */
    t = (char *)malloc(cap);
    REQUIRE(t != NULL);
    n += (size_t)sprintf(t + n, HDR "fibers 1\nfiber A %d 0\n", ACL_MAX_POINTS);
    for (i = 0; i < (size_t)ACL_MAX_POINTS; i++) n += (size_t)sprintf(t + n, "0 0 %zu.%03zu\n", i / 1000, i % 1000);
    n += (size_t)sprintf(t + n, "end\n");
    REQUIRE(n < cap);
    rc = acl_specimen_parse(t, n, "max.txt", &s, err, sizeof err);
    if (rc != 0) fprintf(stderr, "%s\n", err);
    REQUIRE(rc == 0);
    REQUIRE(s.fibers[0].nPoints == ACL_MAX_POINTS);
    REQUIRE(near(s.fibers[0].points[3 * ACL_MAX_POINTS - 1], 0.099999, 1e-15));
    acl_specimen_free(&s);
    free(t);
    return 0;
}

/* The optional fiber properties (KEY VALUE pairs after REFSTRAIN, any order,
 * each at most once) and 'trajectory NAME' header lines. */
static int test_fiber_properties_and_trajectories(void)
{
    static const char text[] = "aclfiber-specimen 1\n"
                               "name props\n"
                               "trajectory passive_flexion\n"
                               "units mm\n"
                               "parameter stiffness 75000\n"
                               "trajectory anterior_laxity\n"
                               "trajectory Passive_flexion\n" /* names are case-sensitive */
                               "trajectory passive\n"         /* a prefix of another name is another name */
                               "trajectory stiffness\n"       /* a parameter's name is no trajectory's */
                               "fibers 5\n"
                               "fiber A 2 0.01 stiffness 820 transitionStrain 0.06 damping 2.46\n"
                               "0 0 0\n0 0 20\n"
                               "fiber B 2 0 damping 0 stiffness 1e9 # bounds: damping 0, stiffness 1e9\n"
                               "0 0 0\n0 0 20\n"
                               "fiber C 2 0 transitionStrain 0.5\n"
                               "0 0 0\n0 0 20\n"
                               "fiber D 2 0\n"
                               "0 0 0\n0 0 20\n"
                               "fiber E 2 -0.5 stiffness 1e-300 transitionStrain 1e-300\n"
                               "0 0 0\n0 0 20\n"
                               "end\n";
    AclSpecimen s;
    char err[ERRLEN];
    const AclFiberData *f;
    int rc = acl_specimen_parse(text, strlen(text), "props.txt", &s, err, sizeof err);
    if (rc != 0) fprintf(stderr, "%s\n", err);
    REQUIRE(rc == 0);
    REQUIRE(s.nTrajectories == 5);
    REQUIRE(s.nFibers == 5);
    f = &s.fibers[0];
    /* N per unit strain and N s per unit strain rate: not scaled by 'units mm' */
    CHECK(f->given == (ACL_FIBER_STIFFNESS | ACL_FIBER_TRANSITION_STRAIN | ACL_FIBER_DAMPING), "A: given %u", f->given);
    CHECK(f->stiffness == 820.0 && f->transitionStrain == 0.06 && f->damping == 2.46, "A: %g %g %g", f->stiffness,
          f->transitionStrain, f->damping);
    CHECK(f->refStrain == 0.01 && f->points[5] == 0.02, "A: refStrain %g, z %g", f->refStrain, f->points[5]);
    f = &s.fibers[1];
    CHECK(f->given == (ACL_FIBER_STIFFNESS | ACL_FIBER_DAMPING), "B: given %u", f->given);
    CHECK(f->stiffness == 1e9 && f->damping == 0.0, "B: %g %g", f->stiffness, f->damping);
    f = &s.fibers[2];
    CHECK(f->given == ACL_FIBER_TRANSITION_STRAIN, "C: given %u", f->given);
    CHECK(f->transitionStrain == 0.5, "C: %g", f->transitionStrain);
    f = &s.fibers[3];
    CHECK(f->given == 0u, "D: given %u", f->given);
    f = &s.fibers[4];
    CHECK(f->given == (ACL_FIBER_STIFFNESS | ACL_FIBER_TRANSITION_STRAIN), "E: given %u", f->given);
    CHECK(f->stiffness == 1e-300 && f->transitionStrain == 1e-300 && f->refStrain == -0.5, "E: %g %g %g", f->stiffness,
          f->transitionStrain, f->refStrain);
    acl_specimen_free(&s);
    REQUIRE(is_zeroed(&s));

    /* VALID has neither */
    REQUIRE(acl_specimen_parse(VALID, strlen(VALID), "valid.txt", &s, err, sizeof err) == 0);
    CHECK(s.nTrajectories == 0, "VALID: %d trajectories", s.nTrajectories);
    CHECK(s.fibers[0].given == 0u && s.fibers[1].given == 0u, "VALID: given %u %u", s.fibers[0].given,
          s.fibers[1].given);
    acl_specimen_free(&s);

    /* ACL_MAX_TRAJECTORIES trajectories are accepted, one more is not */
    {
        char *t = (char *)malloc(64 * (ACL_MAX_TRAJECTORIES + 2) + 200);
        size_t n;
        int i;
        const BadCase c = {"one trajectory too many", NULL, 4 + ACL_MAX_TRAJECTORIES, "more than 64 trajectories"};
        REQUIRE(t != NULL);
        for (int extra = 0; extra < 2; extra++) {
            n = (size_t)sprintf(t, HDR);
            for (i = 0; i < ACL_MAX_TRAJECTORIES + extra; i++) n += (size_t)sprintf(t + n, "trajectory t%d\n", i);
            n += (size_t)sprintf(t + n, ONE "end\n");
            if (extra == 0) {
                rc = acl_specimen_parse(t, n, "traj.txt", &s, err, sizeof err);
                if (rc != 0) fprintf(stderr, "%s\n", err);
                CHECK(rc == 0 && s.nTrajectories == ACL_MAX_TRAJECTORIES, "%d trajectories", s.nTrajectories);
                acl_specimen_free(&s);
            } else {
                CHECK(check_bad(&c, t, n) == 0, "%d trajectories", ACL_MAX_TRAJECTORIES + 1);
            }
        }
        free(t);
    }
    return 0;
}

/* 'parameter NAME VALUE' lines are kept in file order, names as written,
 * values as strtod reads them in the C locale (SI: not scaled by 'units'). */
static int test_parameters(void)
{
    static const char *const names[] = {"stiffness", "_x", "maxIterations",
                                        "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_", "a1"};
    static const char *const values[] = {"1.5e5", "-.5", "100", "+7.25E-3", "1e-300"};
    char text[2048], err[ERRLEN];
    size_t n, k;
    AclSpecimen s;
    int rc;

    n = (size_t)sprintf(text, "aclfiber-specimen 1\nunits mm\n");
    for (k = 0; k < 5; k++) {
        n += (size_t)sprintf(text + n, "parameter %s %s%s\n", names[k], values[k], k == 1 ? "  # comment" : "");
        if (k == 2) n += (size_t)sprintf(text + n, "name p\ntrajectory stiffness\n"); /* between the parameters */
    }
    n += (size_t)sprintf(text + n, ONE "end\n");
    rc = acl_specimen_parse(text, n, "params.txt", &s, err, sizeof err);
    if (rc != 0) fprintf(stderr, "%s\n", err);
    REQUIRE(rc == 0);
    REQUIRE(s.nParameters == 5 && s.parameters != NULL);
    for (k = 0; k < 5; k++) {
        CHECK(strcmp(s.parameters[k].name, names[k]) == 0, "parameter %zu: name '%s'", k + 1, s.parameters[k].name);
        CHECK(s.parameters[k].value == strtod(values[k], NULL), "parameter %zu: value %.17g", k + 1,
              s.parameters[k].value);
    }
    acl_specimen_free(&s);
    REQUIRE(is_zeroed(&s));

    /* none: no array */
    REQUIRE(acl_specimen_parse(HDR ONE "end\n", strlen(HDR ONE "end\n"), "none.txt", &s, err, sizeof err) == 0);
    CHECK(s.nParameters == 0 && s.parameters == NULL, "%d parameters", s.nParameters);
    acl_specimen_free(&s);

    /* duplicates are refused, also when other lines stand between them */
    {
        const BadCase c = {"parameter duplicated",
                           HDR "parameter k 1\nparameter j 2\nsensor_reference 0 0 0 1 0 0 0 1 0 0 0 1\n"
                               "parameter k 3\n",
                           7, "duplicated parameter 'k'"};
        const BadCase d = {"parameter duplicated", HDR "parameter k 1\ntrajectory k\nparameter j 2\nparameter k 1\n", 7,
                           "duplicated parameter 'k'"};
        CHECK(check_bad(&c, c.text, strlen(c.text)) == 0, "%s", c.what);
        CHECK(check_bad(&d, d.text, strlen(d.text)) == 0, "%s", d.what);
    }

    /* ACL_MAX_PARAMETERS are accepted, one more is not */
    {
        char *t = (char *)malloc(32 * (ACL_MAX_PARAMETERS + 2) + 200);
        const BadCase c = {"one parameter too many", NULL, 4 + ACL_MAX_PARAMETERS, "more than 256 parameters"};
        int i, extra;
        REQUIRE(t != NULL);
        for (extra = 0; extra < 2; extra++) {
            n = (size_t)sprintf(t, HDR);
            for (i = 0; i < ACL_MAX_PARAMETERS + extra; i++) n += (size_t)sprintf(t + n, "parameter p%d %d\n", i, -i);
            n += (size_t)sprintf(t + n, ONE "end\n");
            if (extra == 0) {
                rc = acl_specimen_parse(t, n, "many.txt", &s, err, sizeof err);
                if (rc != 0) fprintf(stderr, "%s\n", err);
                CHECK(rc == 0 && s.nParameters == ACL_MAX_PARAMETERS, "%d parameters", s.nParameters);
                CHECK(rc == 0 && strcmp(s.parameters[255].name, "p255") == 0 && s.parameters[255].value == -255.0,
                      "the last parameter");
                acl_specimen_free(&s);
            } else {
                CHECK(check_bad(&c, t, n) == 0, "%d parameters", ACL_MAX_PARAMETERS + 1);
            }
        }
        free(t);
    }
    return 0;
}

/* A file cut at any byte: accepted only once 'end' is complete, otherwise
 * refused with FILE:LINE inside the part that is left, output zeroed. */
static int test_truncated_everywhere(void)
{
    const size_t full = strlen(VALID);
    const size_t complete = (size_t)(strstr(VALID, "\nend\n") - VALID) + 4;
    size_t n;
    int failures = 0;
    for (n = 0; n <= full; n++) {
        AclSpecimen s;
        char err[ERRLEN];
        unsigned long lines = 1, line = 0;
        size_t i;
        int rc;
        for (i = 0; i < n; i++) lines += VALID[i] == '\n' && i + 1 < n;
        memset(&s, 0x5a, sizeof s);
        rc = acl_specimen_parse(VALID, n, "cut.txt", &s, err, sizeof err);
        if (rc == 0) {
            acl_specimen_free(&s);
            if (n < complete) {
                fprintf(stderr, "cut at %zu bytes: accepted\n", n);
                failures++;
            }
            continue;
        }
        if (n >= complete || !is_zeroed(&s) || sscanf(err, "cut.txt:%lu: ", &line) != 1 || line < 1 || line > lines) {
            fprintf(stderr, "cut at %zu bytes (%lu lines): \"%s\"\n", n, lines, err);
            failures++;
        }
    }
    REQUIRE(failures == 0);
    return 0;
}

/* Messages are truncated safely; NULL/zero-length buffers are accepted. */
static int test_err_buffer(void)
{
    static const char text[] = "aclfiber-specimen 2\n";
    AclSpecimen s;
    char small[8];
    memset(small, 'z', sizeof small);
    REQUIRE(acl_specimen_parse(text, strlen(text), "a-long-file-name.txt", &s, small, sizeof small) != 0);
    REQUIRE(memchr(small, '\0', sizeof small) != NULL);
    REQUIRE(strncmp(small, "a-long-", 7) == 0);
    REQUIRE(acl_specimen_parse(text, strlen(text), "x", &s, NULL, 0) != 0);
    REQUIRE(is_zeroed(&s));
    small[0] = 'q';
    REQUIRE(acl_specimen_parse(text, strlen(text), "x", &s, small, 0) != 0);
    REQUIRE(small[0] == 'q');
    REQUIRE(acl_specimen_parse(NULL, 0, "x", &s, NULL, 0) != 0);
    REQUIRE(acl_specimen_parse(VALID, strlen(VALID), "x", NULL, NULL, 0) != 0);
    return 0;
}

static int test_free_zeroed(void)
{
    AclSpecimen s;
    memset(&s, 0, sizeof s);
    acl_specimen_free(&s);
    acl_specimen_free(NULL);
    REQUIRE(is_zeroed(&s));
    return 0;
}

/* ----------------------------------------------------------------- load */

static int write_file(const char *path, const char *data, size_t n)
{
    FILE *f = fopen(path, "wb");
    if (f == NULL) return 1;
    if (n > 0 && fwrite(data, 1, n, f) != n) {
        fclose(f);
        return 1;
    }
    return fclose(f) != 0;
}

/* A valid specimen padded with comment lines to exactly size bytes. */
static int write_padded(const char *path, size_t size)
{
    size_t n = strlen(VALID), line = 4000;
    char *buf = (char *)malloc(size);
    size_t pos;
    int rc;
    if (buf == NULL || size < n + 2) return 1;
    memcpy(buf, VALID, n);
    pos = n;
    while (pos < size) {
        size_t k = size - pos < line ? size - pos : line;
        buf[pos] = '#';
        memset(buf + pos + 1, '-', k - 1);
        buf[pos + k - 1] = '\n';
        pos += k;
    }
    rc = write_file(path, buf, size);
    free(buf);
    return rc;
}

static int test_load(const char *dir)
{
    char path[1024], missing[1024], err[ERRLEN], want[1100];
    AclSpecimen s;
    const size_t limit = (size_t)64 * 1024 * 1024;

    REQUIRE(strlen(dir) < 900);
    sprintf(path, "%s/aclfiber_test_specimen.tmp", dir);
    sprintf(missing, "%s/aclfiber_no_such_file.txt", dir);

    REQUIRE(write_file(path, VALID, strlen(VALID)) == 0);
    REQUIRE(acl_specimen_load(path, &s, err, sizeof err) == 0);
    REQUIRE(s.nFibers == 2 && s.fibers[1].nPoints == 2);
    acl_specimen_free(&s);

    memset(&s, 0x5a, sizeof s);
    REQUIRE(acl_specimen_load(missing, &s, err, sizeof err) != 0);
    sprintf(want, "%s:0: ", missing);
    REQUIRE(strncmp(err, want, strlen(want)) == 0);
    REQUIRE(is_zeroed(&s));

    REQUIRE(write_file(path, "", 0) == 0);
    REQUIRE(acl_specimen_load(path, &s, err, sizeof err) != 0);
    sprintf(want, "%s:1: ", path);
    REQUIRE(strncmp(err, want, strlen(want)) == 0 && strstr(err, "empty") != NULL);

    /* A parse error names the path and line. */
    REQUIRE(write_file(path, "aclfiber-specimen 1\nname s\nunits inch\n", 38) == 0);
    REQUIRE(acl_specimen_load(path, &s, err, sizeof err) != 0);
    sprintf(want, "%s:3: ", path);
    REQUIRE(strncmp(err, want, strlen(want)) == 0);

    /* Exactly 64 MiB is accepted, one byte more is not. */
    REQUIRE(write_padded(path, limit) == 0);
    if (acl_specimen_load(path, &s, err, sizeof err) != 0) fprintf(stderr, "%s\n", err);
    REQUIRE(s.nFibers == 2);
    acl_specimen_free(&s);
    REQUIRE(write_padded(path, limit + 1) == 0);
    memset(&s, 0x5a, sizeof s);
    REQUIRE(acl_specimen_load(path, &s, err, sizeof err) != 0);
    sprintf(want, "%s:0: ", path);
    REQUIRE(strncmp(err, want, strlen(want)) == 0 && strstr(err, "64 MiB") != NULL);
    REQUIRE(is_zeroed(&s));

    remove(path);
    REQUIRE(acl_specimen_load(NULL, &s, err, sizeof err) != 0);

    /* why a file cannot be read is said */
    REQUIRE(acl_specimen_load(missing, &s, err, sizeof err) != 0);
    REQUIRE(strstr(err, "cannot open the file: no such file or directory") != NULL);
    /* a directory is refused by what it is, before it is opened */
    REQUIRE(acl_specimen_load(dir, &s, err, sizeof err) != 0);
    sprintf(want, "%s:0: is not a regular file (a directory)", dir);
    REQUIRE(strcmp(err, want) == 0);
    REQUIRE(acl_file_kind(dir) == ACL_FILE_DIRECTORY && acl_file_kind(missing) == ACL_FILE_MISSING);
    REQUIRE(is_zeroed(&s));
    return 0;
}

int main(int argc, char **argv)
{
    const char *dir = argc > 1 ? argv[1] : ".";
    /* each test returns 1 at its first failed REQUIRE; check.h counts them */
    test_valid();
    test_valid_boundaries();
    test_valid_limits();
    test_comma_locale();
    test_bad_cases();
    test_nul_byte();
    test_long_line();
    test_accepted_edges();
    test_fiber_properties_and_trajectories();
    test_parameters();
    test_truncated_everywhere();
    test_err_buffer();
    test_free_zeroed();
    test_load(dir);
    return check_finish();
}
