/* Test plugin: a shared library without the entry symbol (a user's own library, not a plugin). */
#if defined(__GNUC__)
__attribute__((visibility("default")))
#endif
int not_a_mabdi_plugin(void) {
  return 42;
}
