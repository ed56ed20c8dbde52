/* Test plugin: one built against a future plugin.h (ABI version 2); the host must refuse it. */
#include <mabdi_bench/plugin.h>

#include <stddef.h>

static const mabdi_plugin kPlugin = {2u, sizeof(mabdi_plugin) + 16, "from_the_future", "2", 0, NULL};

MABDI_PLUGIN_EXPORT const mabdi_plugin* mabdi_bench_plugin(void) { return &kPlugin; }
