// The ballu-syncd program itself, two processes (a robot and a workstation) with traffic for a few seconds:
// a stream and a renamed stream up, a latest channel down, control sessions relayed to a Unix echo agent at the
// same time, and the robot's bus recreated half-way (the robot's daemon re-attaches, the workstation's maps the
// new numbers after its head). Both must exit 0 on SIGTERM. In the TSan build (scripts/cpp-tests.sh) this is
// the daemon under ThreadSanitizer: TSAN_OPTIONS=halt_on_error=1 (set by ctest) makes any race an exit code.
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>

#include <fstream>
#include <sstream>

#include "sync/daemon_common.hpp"

extern char** environ;

using namespace daemon_test;

namespace {

struct Proc {
  pid_t pid = -1;
  std::string log;
  Proc(const std::vector<std::string>& args, std::string log_path) : log(std::move(log_path)) {
    std::vector<char*> argv;
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, 2, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
    posix_spawn_file_actions_adddup2(&fa, 2, 1);
    CHECK(::posix_spawn(&pid, argv[0], &fa, nullptr, argv.data(), environ) == 0);
    posix_spawn_file_actions_destroy(&fa);
  }
  std::string output() const {
    std::ifstream in(log);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
  }
  int stop() {
    if (pid < 0) return -1;
    ::kill(pid, SIGTERM);
    int status = 0;
    const int64_t deadline = bus::monotonic_ns() + 30'000'000'000;
    while (::waitpid(pid, &status, WNOHANG) == 0) {
      if (bus::monotonic_ns() > deadline) {
        ::kill(pid, SIGKILL);
        ::waitpid(pid, &status, 0);
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    pid = -1;
    return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  }
  ~Proc() {
    if (pid >= 0) stop();
  }
};

}  // namespace

TEST(two_daemon_processes_with_traffic_control_sessions_and_a_recreated_bus) {
  const char* syncd = std::getenv("BALLU_SYNCD");
  CHECK(syncd != nullptr);
  if (!syncd) return;
  Env env;
  EchoAgent agent(env.sock);
  const std::string rns = unique_ns("proc-rob"), wns = unique_ns("proc-ws");
  std::optional<bus::Bus> robot(bus::Bus::create(rns, table()));
  bus::Bus ws = bus::Bus::create(wns, table());
  const std::string addr = "127.0.0.1:" + std::to_string(env.port);
  Proc rd({syncd, "-n", rns, "--name", "robot", "--listen", addr, "--key", env.key, "--send", "imu,events",
           "--recv", "knee_cmd", "--control-socket", env.sock, "--heartbeat-s", "0.05", "--link-timeout-s", "3"},
          env.dir + "/robot.log");
  CHECK(wait_until([&] { return contains(rd.output(), "listening"); }, 20));
  Proc wd({syncd, "-n", wns, "--name", "ws", "--connect", addr, "--key", env.key, "--send", "knee_cmd", "--recv",
           "imu,events=robot_events", "--heartbeat-s", "0.05", "--link-timeout-s", "3", "--backoff-s", "0.05",
           "--backoff-max-s", "0.2"},
          env.dir + "/ws.log");
  auto dst = ws.stream_reader("imu", bus::Start::kOldest);
  std::vector<double> got;
  std::vector<uint64_t> seqs;
  {
    auto imu = robot->writer("imu");
    write_imu(imu, 1, 1);
    CHECK(wait_until([&] { drain_imu(dst, got, &seqs); return !got.empty(); }, 30));  // the link is up
  }

  std::atomic<bool> done{false};
  std::atomic<int> control_rounds{0}, control_failures{0};
  std::vector<std::thread> clients;
  for (int i = 0; i < 2; ++i) {
    clients.emplace_back([&, i] {
      while (!done.load()) {
        try {
          sync::ControlClient c("127.0.0.1", env.port, env.key, 10.0);
          for (int k = 0; k < 10 && !done.load(); ++k) {
            const std::string msg = "c" + std::to_string(i) + " " + std::to_string(k) + "\n";
            send_text(c, msg);
            if (read_text(c, msg.size()) == msg) {
              ++control_rounds;
            } else {
              ++control_failures;
            }
          }
        } catch (const std::exception& e) {
          std::fprintf(stderr, "control client: %s\n", e.what());
          ++control_failures;
        }
      }
    });
  }
  // Down: a latest channel from the workstation.
  std::thread down([&] {
    auto knee = ws.writer("knee_cmd");
    struct { int64_t t; double target[2]; } k{0, {0.5, 0.25}};
    while (!done.load()) {
      knee.write(&k, sizeof k);
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
  });
  // Up: 1.5 s of imu at ~2 kHz, the bus recreated, 1.5 s more.
  int64_t next = 2;
  for (int phase = 0; phase < 2; ++phase) {
    auto imu = robot->writer("imu");
    auto ev = robot->writer("events");
    const int64_t until = bus::monotonic_ns() + 1'500'000'000;
    const int64_t first = phase == 0 ? next : 100'001;
    next = first;
    while (bus::monotonic_ns() < until) {
      write_imu(imu, next, 4);
      next += 4;
      struct { int64_t t; int32_t code; int32_t pad; } e{next, static_cast<int32_t>(next), 0};
      ev.write(&e, ev.record_size());
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
      drain_imu(dst, got, &seqs);
    }
    if (phase == 0) {
      const int64_t last = next - 1;
      CHECK(wait_until([&] { drain_imu(dst, got, &seqs); return !got.empty() && got.back() == double(last); }, 30));
      // The robot's supervisor restarts: a new bus, numbers from 1.
      robot.reset();
      bus::Bus::remove(rns);
      robot.emplace(bus::Bus::create(rns, table()));
      CHECK(wait_until([&] { return contains(rd.output(), "attached to the new bus"); }, 30));
      // Written once the workstation resumed on the new bus (what is written before and overflows the
      // 64-record ring would be lost, and rightly counted so).
      CHECK(wait_until([&] { return contains(wd.output(), "the peer's bus was recreated"); }, 30));
    }
  }
  const int64_t last = next - 1;
  CHECK(wait_until([&] { drain_imu(dst, got, &seqs); return !got.empty() && got.back() == double(last); }, 30));
  done.store(true);
  for (auto& t : clients) t.join();
  down.join();

  // Every record of both buses arrived, in order, with local numbers 1, 2, ... (no gap made up).
  bool ordered = true;
  for (size_t i = 1; i < seqs.size(); ++i) ordered = ordered && seqs[i] == seqs[i - 1] + 1;
  CHECK(ordered);
  CHECK(got.size() > 100);
  CHECK(control_rounds.load() > 10);
  CHECK_EQ(control_failures.load(), 0);
  auto knee = robot->latest_reader("knee_cmd", bus::Start::kOldest);
  CHECK(wait_until([&] { return knee.has_new(); }, 10));  // the new bus has the workstation's command
  const int wrc = wd.stop(), rrc = rd.stop();
  CHECK_EQ(wrc, 0);
  CHECK_EQ(rrc, 0);
  const std::string logs = rd.output() + wd.output();
  CHECK(!contains(logs, "ThreadSanitizer"));
  CHECK(!contains(logs, "AddressSanitizer"));
  CHECK(!contains(logs, "runtime error"));
  if (check::failures() > 0) std::fprintf(stderr, "--- robot:\n%s--- workstation:\n%s", rd.output().c_str(), wd.output().c_str());
  robot.reset();
  bus::Bus::remove(rns);
  bus::Bus::remove(wns);
  ::unlink(sync::EpochStore::default_path(wns, "ws").c_str());
  ::unlink(sync::EpochStore::default_path(rns, "robot").c_str());
  ::unlink((env.dir + "/robot.log").c_str());
  ::unlink((env.dir + "/ws.log").c_str());
}
