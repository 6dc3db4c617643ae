#include "number_text.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

const char *acl_number_text(double x, double other, AclNumberText *t)
{
    char shown[32];
    snprintf(shown, sizeof shown, "%g", other);
    for (int digits = 6; digits < 17; digits++) {
        snprintf(t->s, sizeof t->s, "%.*g", digits, x);
        double read = strtod(t->s, NULL);
        if (x == other || isnan(x) || isnan(other) ||
            ((x > other ? read > other : read < other) && strcmp(t->s, shown) != 0))
            return t->s;
    }
    snprintf(t->s, sizeof t->s, "%.17g", x);
    return t->s;
}
