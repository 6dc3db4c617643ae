#include "number_text.h"

#include <stdio.h>
#include <stdlib.h>

const char *acl_number_text(double x, AclNumberText *t)
{
    for (int digits = 6; digits < 17; digits++) {
        snprintf(t->s, sizeof t->s, "%.*g", digits, x);
        if (strtod(t->s, NULL) == x) return t->s;
    }
    snprintf(t->s, sizeof t->s, "%.17g", x);
    return t->s;
}
