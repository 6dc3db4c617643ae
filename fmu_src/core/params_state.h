/* The ligament model's parameters in a serialized state (state.h codec):
 * used by the model state (model.c) and the FMU state (acl_adapter.c). */
#ifndef ACL_PARAMS_STATE_H
#define ACL_PARAMS_STATE_H

#include "acl_model.h"
#include "state.h"

/* The model parameters, every AclParams field in its order: i32 for the
 * int fields, f64 for the double ones (ACL_STATE_PARAMS_BYTES in all).  The
 * reader does not check their ranges (acl_params_check does). */
#define ACL_STATE_PARAMS_BYTES (5 * 4 + 12 * 8)
void acl_state_write_params(AclStateWriter *w, const AclParams *p);
int acl_state_read_params(AclStateReader *r, AclParams *p);

#endif
