// One-thread OpenMP regions run inline in mdreg-eval and in mdreg._core (batch's workers).
//
// PCL's kd-tree (KdTreeFLANN) answers every single-point query through FLANN's batch search, which
// opens `#pragma omp parallel num_threads(1)`. libgomp builds a team of one for it and, at the
// region's end, issues a futex wake on the team barrier even though no thread waits: one system
// call per neighbour query, hundreds of thousands per sample (normals, SIFT keypoints, FPFH,
// SHOT, ICP). Measured on 10 milk and grabber-1 samples at 1 thread: 18.3-20.5 s with it,
// 16.2-17.4 s without (tools/bench/eval/stages.py), with identical results.
//
// This definition interposes libgomp's entry point: the executable's symbol comes first in the
// dynamic lookup (see the link option in CMakeLists.txt), and in _core, loaded by Python with
// dlopen, it comes before libgomp in the module's own lookup scope, as long as nothing loaded
// libgomp globally before it (tests/python/test_batch.py checks PCL's calls bind here; if another
// module did, the regions just go to libgomp, as before). A region of one thread is the function
// called on this thread, which is what a team of one does; any other region goes to libgomp.
// Inside, omp_get_thread_num() is 0 and omp_get_num_threads() is 1 either way, and barriers and
// worksharing without a team are no-ops in libgomp. No OpenMP library offers this switch.
#include <dlfcn.h>

#include <cstdio>
#include <cstdlib>

extern "C" {

using OmpBody = void (*)(void*);
using GompParallel = void (*)(OmpBody, void*, unsigned, unsigned);

__attribute__((visibility("default"))) void GOMP_parallel(OmpBody fn, void* data, unsigned num_threads,
                                                          unsigned flags) {
  if (num_threads == 1) {
    fn(data);
    return;
  }
  static const GompParallel real = reinterpret_cast<GompParallel>(dlsym(RTLD_NEXT, "GOMP_parallel"));
  if (!real) {
    std::fputs("mdreg-eval: libgomp's GOMP_parallel not found\n", stderr);
    std::abort();
  }
  real(fn, data, num_threads, flags);
}

}  // extern "C"
