# The standard metrics (eval/src/metrics, eval/METRICS.md) on hand-computed cases.
if(TARGET mdreg_metrics)
  mdreg_add_test(metrics_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/metrics_test.cpp LIBS mdreg_metrics)
endif()
# The protocols against their reference code's numbers (tests/eval/protocols_test.cpp).
if(TARGET mdreg_metrics)
  mdreg_add_test(protocols_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/protocols_test.cpp LIBS mdreg_metrics
    mdreg_features2d)
endif()
