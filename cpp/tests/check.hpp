// A minimal test framework: TEST(name) { CHECK(cond); CHECK_EQ(a, b); CHECK_THROWS_CODE(expr, code); }.
// Each test binary's main() runs every registered test and returns non-zero if any check failed.
#pragma once

#include <cstdio>
#include <cstdlib>
#include <exception>
#include <functional>
#include <sstream>
#include <string>
#include <vector>

namespace check {

struct Test {
  const char* name;
  std::function<void()> body;
};

inline std::vector<Test>& registry() {
  static std::vector<Test> tests;
  return tests;
}
inline int& failures() {
  static int n = 0;
  return n;
}

struct Register {
  Register(const char* name, std::function<void()> body) { registry().push_back({name, std::move(body)}); }
};

inline void fail(const char* file, int line, const std::string& what) {
  std::fprintf(stderr, "%s:%d: FAILED: %s\n", file, line, what.c_str());
  ++failures();
}

template <class A, class B>
void check_eq(const A& a, const B& b, const char* ea, const char* eb, const char* file, int line) {
  if (!(a == b)) {
    std::ostringstream os;
    os << ea << " == " << eb << " (" << a << " vs " << b << ")";
    fail(file, line, os.str());
  }
}

}  // namespace check

#define CHECK_CONCAT2(a, b) a##b
#define CHECK_CONCAT(a, b) CHECK_CONCAT2(a, b)
#define TEST(name)                                                                   \
  static void name();                                                                \
  static const check::Register CHECK_CONCAT(register_, name){#name, &name};         \
  static void name()
#define CHECK(cond) \
  do {              \
    if (!(cond)) check::fail(__FILE__, __LINE__, #cond); \
  } while (0)
#define CHECK_EQ(a, b) check::check_eq((a), (b), #a, #b, __FILE__, __LINE__)
#define CHECK_THROWS_CODE(expr, error_code)                                                          \
  do {                                                                                               \
    bool thrown_ = false;                                                                            \
    try {                                                                                            \
      (void)(expr);                                                                                  \
    } catch (const ballu::bus::Error& e_) {                                                          \
      thrown_ = true;                                                                                \
      if (e_.code() != (error_code)) check::fail(__FILE__, __LINE__, std::string("wrong code: ") + e_.what()); \
    }                                                                                                \
    if (!thrown_) check::fail(__FILE__, __LINE__, "no exception from " #expr);                       \
  } while (0)

int main() {
  for (const auto& t : check::registry()) {
    const int before = check::failures();
    try {
      t.body();
    } catch (const std::exception& e) {
      check::fail(__FILE__, __LINE__, std::string(t.name) + " threw: " + e.what());
    }
    std::printf("%s %s\n", check::failures() == before ? "ok  " : "FAIL", t.name);
  }
  return check::failures() == 0 ? 0 : 1;
}
