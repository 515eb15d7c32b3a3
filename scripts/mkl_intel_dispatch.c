/* Makes oneMKL take the code path it takes on an Intel CPU, for regenerating the first edition's (-v0)
 * datasets on an AMD CPU bit for bit (docs/datasets_v0.md, "Regenerating this edition on an AMD CPU").
 *
 * oneMKL, linked into torch's CPU wheel, picks its AVX-512 kernels only on a CPU it identifies as Intel
 * (mkl_serv_intel_cpu_true) and a generic path elsewhere; the -v0 behaviour policies' float32 matmuls then
 * round differently, so an AMD EPYC drew another sample than the Intel Xeon the first edition was made on.
 * Preloading these two answers makes MKL dispatch as on the Xeon (check with MKL_VERBOSE=1):
 *
 *     gcc -shared -fPIC -O2 -o /tmp/libmkl_intel_dispatch.so scripts/mkl_intel_dispatch.c
 *     LD_PRELOAD=/tmp/libmkl_intel_dispatch.so OMP_NUM_THREADS=1 python examples/generate_datasets.py ...
 *
 * The current edition (-v1) does not need it: its actions are rounded exactly (torchrl_bies/behavior/exact.py).
 */
int mkl_serv_intel_cpu_true(void) { return 1; }
int mkl_serv_intel_cpu(void) { return 1; }
