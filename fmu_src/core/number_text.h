/* Numbers in messages: two different values never read the same. */
#ifndef ACL_NUMBER_TEXT_H
#define ACL_NUMBER_TEXT_H

typedef struct {
    char s[32];
} AclNumberText;

/* x with %g's six significant digits, or as many more as it takes to read
 * back as x (at most 17); returns t->s. */
const char *acl_number_text(double x, AclNumberText *t);

#endif
