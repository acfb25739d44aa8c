#include "common/progress_line.h"

#include <fcntl.h>
#include <gtest/gtest.h>
#include <pty.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <regex>
#include <sstream>
#include <string>

namespace rdvo::console {
namespace {

std::string Line(int i) {
  char buf[128];
  std::snprintf(buf, sizeof(buf), "line %05d %s", i, std::string(80, 'x').c_str());
  return buf;
}

// Everything readable from a non-blocking fd.
std::string Drain(int fd) {
  std::string out;
  char buf[65536];
  for (;;) {
    const ssize_t n = ::read(fd, buf, sizeof(buf));
    if (n <= 0) break;
    out.append(buf, static_cast<size_t>(n));
  }
  return out;
}

// Checks that `text` is whole lines: data lines in increasing order and drop notices, each notice
// counting exactly the data lines missing before the line after it. Returns the data lines seen.
int CheckWholeLines(const std::string& text, int total, int64_t dropped, const std::string& eol) {
  const std::regex data("line (\\d{5}) x{80}");
  const std::regex notice("\\((\\d+) progress line\\(s\\) not shown: .*metrics\\.jsonl has every step\\)");
  std::istringstream in(text);
  int seen = 0, next = 0, pending = 0;
  int64_t noticed = 0;
  for (std::string l; std::getline(in, l);) {
    if (!eol.empty() && !l.empty() && l.back() == '\r') l.pop_back();  // a terminal's \r\n
    std::smatch m;
    if (std::regex_match(l, m, notice)) {
      pending = std::stoi(m[1]);
      noticed += pending;
      continue;
    }
    EXPECT_TRUE(std::regex_match(l, m, data)) << "not a whole line: '" << l << "'";
    if (!std::regex_match(l, m, data)) continue;
    const int i = std::stoi(m[1]);
    EXPECT_EQ(i, next + pending) << "line " << i << " after " << next - 1 << " with " << pending << " noticed";
    next = i + 1;
    pending = 0;
    ++seen;
  }
  EXPECT_LE(next, total);
  EXPECT_EQ(noticed + (total - next), dropped) << "every drop is reported by a later line or is at the end";
  return seen;
}

// A pipe nobody reads: 2000 lines (~190 KB) into a 64 KB pipe never block, some are dropped, what
// arrives is whole lines, and the drops are counted exactly.
TEST(ProgressLine, APipeThatIsNotReadDropsLinesInsteadOfBlocking) {
  int p[2];
  ASSERT_EQ(::pipe(p), 0);
  const int total = 2000;
  int64_t dropped = 0;
  {
    ProgressLineWriter w(p[1]);
    for (int i = 0; i < total; ++i) w.WriteLine(Line(i));
    dropped = w.dropped();
    EXPECT_GT(dropped, 0);
    EXPECT_LT(dropped, total);
    EXPECT_EQ(::fcntl(p[1], F_GETFL) & O_NONBLOCK, 0) << "the caller's descriptor must stay blocking";
    ::fcntl(p[0], F_SETFL, O_NONBLOCK);
    const std::string got = Drain(p[0]);
    const int seen = CheckWholeLines(got, total, dropped, "");
    EXPECT_EQ(seen + dropped, total);
    // Once read again, the next line goes through, preceded by the count of lines dropped since the
    // last one that did.
    EXPECT_TRUE(w.WriteLine("after"));
    const std::string tail = Drain(p[0]);
    const std::regex re("\\((\\d+) progress line\\(s\\) not shown: [^\\n]*\\)\\nafter\\n");
    std::smatch m;
    ASSERT_TRUE(std::regex_match(tail, m, re)) << tail;
    EXPECT_EQ(std::stoll(m[1]), total - 1 - [&] {
      // the index of the last data line that arrived
      const auto pos = got.rfind("line ");
      return std::stoi(got.substr(pos + 5, 5));
    }());
  }
  ::close(p[0]);
  ::close(p[1]);
}

// The case under mpirun: a pseudo-terminal whose master side nobody reads.
TEST(ProgressLine, APseudoTerminalThatIsNotReadDropsLinesInsteadOfBlocking) {
  int master = -1, slave = -1;
  if (::openpty(&master, &slave, nullptr, nullptr, nullptr) != 0) GTEST_SKIP() << "openpty failed (no /dev/pts)";
  const int total = 2000;
  ProgressLineWriter w(slave);
  for (int i = 0; i < total; ++i) w.WriteLine(Line(i));
  EXPECT_GT(w.dropped(), 0);
  EXPECT_LT(w.dropped(), total);
  EXPECT_EQ(::fcntl(slave, F_GETFL) & O_NONBLOCK, 0);
  ::close(master);
  ::close(slave);
}

TEST(ProgressLine, ARegularFileGetsEveryLine) {
  char name[] = "/tmp/rdvo-progress-XXXXXX";
  const int fd = ::mkstemp(name);
  ASSERT_GE(fd, 0);
  {
    ProgressLineWriter w(fd);
    for (int i = 0; i < 3000; ++i) ASSERT_TRUE(w.WriteLine(Line(i)));
    EXPECT_EQ(w.dropped(), 0);
  }
  ::close(fd);
  std::ifstream in(name);
  std::stringstream s;
  s << in.rdbuf();
  EXPECT_EQ(CheckWholeLines(s.str(), 3000, 0, ""), 3000);
  std::remove(name);
}

}  // namespace
}  // namespace rdvo::console
