/* LD_PRELOAD shim for preprocess/file_lock_test.cc: makes one folder behave like a file system without
 * file locks (NFS without lockd, Lustre mounted without flock, Cray DVS), the place where HDF5 >= 1.10
 * fails its open with "unable to lock file".
 *
 * flock() and the fcntl() lock commands (F_GETLK, F_SETLK, F_SETLKW and their OFD variants) on a file
 * below $RDVO_NOLOCK_DIR fail with errno $RDVO_NOLOCK_ERRNO: ENOLCK (the default; NFS without lockd),
 * ENOSYS (Lustre without flock), ENOTSUP, EIO, or a number. Read on every call, so a test can change
 * both between two opens. Unset RDVO_NOLOCK_DIR: the shim passes everything to the C library.
 * Every other call, and every file elsewhere, goes to the C library untouched.
 *
 * rdvo_nolock_shim_refusals() counts the refused calls: the test finds it with dlsym() to prove the
 * shim is loaded, and compares counts to prove that a reader asked for no lock at all. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <unistd.h>

static long refusals;

long rdvo_nolock_shim_refusals(void) { return __atomic_load_n(&refusals, __ATOMIC_SEQ_CST); }

static int RefusalErrno(void) {
  const char* e = getenv("RDVO_NOLOCK_ERRNO");
  if (!e || !*e || strcmp(e, "ENOLCK") == 0) return ENOLCK;
  if (strcmp(e, "ENOSYS") == 0) return ENOSYS;
  if (strcmp(e, "ENOTSUP") == 0) return ENOTSUP;
  if (strcmp(e, "EIO") == 0) return EIO;
  const int n = atoi(e);
  return n > 0 ? n : ENOLCK;
}

/* True when fd names a file below $RDVO_NOLOCK_DIR (an absolute path without a trailing slash). */
static int BelowNoLockDir(int fd) {
  const char* dir = getenv("RDVO_NOLOCK_DIR");
  if (!dir || !*dir) return 0;
  char link[64], target[4096];
  snprintf(link, sizeof(link), "/proc/self/fd/%d", fd);
  const ssize_t n = readlink(link, target, sizeof(target) - 1);
  if (n <= 0) return 0;
  target[n] = '\0';
  const size_t len = strlen(dir);
  return strncmp(target, dir, len) == 0 && target[len] == '/';
}

/* Refuses the call (returns 1, errno set) when fd is below the folder. */
static int Refuse(int fd) {
  if (!BelowNoLockDir(fd)) return 0;
  __atomic_add_fetch(&refusals, 1, __ATOMIC_SEQ_CST);
  errno = RefusalErrno();
  return 1;
}

static int IsLockCommand(int cmd) {
  switch (cmd) {
    case F_GETLK:
    case F_SETLK:
    case F_SETLKW:
#ifdef F_OFD_GETLK
    case F_OFD_GETLK:
    case F_OFD_SETLK:
    case F_OFD_SETLKW:
#endif
      return 1;
    default:
      return 0;
  }
}

typedef int (*FlockFn)(int, int);
typedef int (*FcntlFn)(int, int, ...);

int flock(int fd, int operation) {
  static FlockFn real;
  if (Refuse(fd)) return -1;
  if (!real) real = (FlockFn)dlsym(RTLD_NEXT, "flock");
  return real(fd, operation);
}

/* fcntl's third argument is an int or a pointer by command; like the C library, pass it on as a pointer. */
int fcntl(int fd, int cmd, ...) {
  static FcntlFn real;
  va_list ap;
  va_start(ap, cmd);
  void* arg = va_arg(ap, void*);
  va_end(ap);
  if (IsLockCommand(cmd) && Refuse(fd)) return -1;
  if (!real) real = (FcntlFn)dlsym(RTLD_NEXT, "fcntl");
  return real(fd, cmd, arg);
}

/* glibc >= 2.28 also exports fcntl64 (what code built with _FILE_OFFSET_BITS=64 may call); on 64-bit
 * Linux it is the same call. */
int fcntl64(int fd, int cmd, ...) __attribute__((alias("fcntl")));
