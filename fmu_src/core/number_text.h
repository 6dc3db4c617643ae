/* Numbers in messages that compare a value with another (a bound, a
 * tolerance): the value never reads as the other. */
#ifndef ACL_NUMBER_TEXT_H
#define ACL_NUMBER_TEXT_H

typedef struct {
    char s[32];
} AclNumberText;

/* x with %g's six significant digits, or as many more (at most 17) as it
 * takes for the text to read back on x's side of `other` (not as other, nor
 * beyond it) and to differ from other's %g text; %g alone if x == other or
 * either is NaN.  Returns t->s.  The other value is printed with %g beside it. */
const char *acl_number_text(double x, double other, AclNumberText *t);

#endif
