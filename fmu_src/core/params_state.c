/* See params_state.h. */
#include "params_state.h"

void acl_state_write_params(AclStateWriter *w, const AclParams *p)
{
    acl_sw_i32(w, p->particlesPerFiber);
    acl_sw_f64(w, p->stiffness);
    acl_sw_f64(w, p->stiffnessScale);
    acl_sw_f64(w, p->damping);
    acl_sw_f64(w, p->bendingStiffness);
    acl_sw_f64(w, p->bendingDamping);
    acl_sw_f64(w, p->interFiberViscosity);
    acl_sw_f64(w, p->mass);
    acl_sw_i32(w, p->solver);
    acl_sw_f64(w, p->tolerance);
    acl_sw_f64(w, p->maxStep);
    acl_sw_i32(w, p->geometryOutputs);
    acl_sw_i32(w, p->axialLaw);
    acl_sw_f64(w, p->transitionStrain);
    acl_sw_i32(w, p->maxIterations);
    acl_sw_f64(w, p->relTol);
    acl_sw_f64(w, p->absTol);
}

static void read_int(AclStateReader *r, int *v, const char *what)
{
    int32_t i = 0;
    acl_sr_i32(r, &i, what);
    *v = (int)i;
}

int acl_state_read_params(AclStateReader *r, AclParams *p)
{
    read_int(r, &p->particlesPerFiber, "parameter particlesPerFiber");
    acl_sr_f64(r, &p->stiffness, "parameter stiffness");
    acl_sr_f64(r, &p->stiffnessScale, "parameter stiffnessScale");
    acl_sr_f64(r, &p->damping, "parameter damping");
    acl_sr_f64(r, &p->bendingStiffness, "parameter bendingStiffness");
    acl_sr_f64(r, &p->bendingDamping, "parameter bendingDamping");
    acl_sr_f64(r, &p->interFiberViscosity, "parameter interFiberViscosity");
    acl_sr_f64(r, &p->mass, "parameter mass");
    read_int(r, &p->solver, "parameter solver");
    acl_sr_f64(r, &p->tolerance, "parameter tolerance");
    acl_sr_f64(r, &p->maxStep, "parameter maxStep");
    read_int(r, &p->geometryOutputs, "parameter geometryOutputs");
    read_int(r, &p->axialLaw, "parameter axialLaw");
    acl_sr_f64(r, &p->transitionStrain, "parameter transitionStrain");
    read_int(r, &p->maxIterations, "parameter maxIterations");
    acl_sr_f64(r, &p->relTol, "parameter relTol");
    acl_sr_f64(r, &p->absTol, "parameter absTol");
    return r->failed;
}
