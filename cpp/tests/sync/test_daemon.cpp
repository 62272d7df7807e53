// The daemon in-process (run_daemon on threads, real sockets, real buses): a control session relayed to a Unix
// echo server; several control sessions at once while a mirror session runs (the accept loop is not held up
// by a running session); the refusals (no agent, no control offered, control only, wrong key); a renamed
// channel; a newer mirror session replacing the running one; a sender whose bus was recreated.
#include "sync/daemon_common.hpp"

using namespace daemon_test;


TEST(a_control_session_is_relayed_to_the_agent_and_back) {
  Env env;
  EchoAgent agent(env.sock);
  auto cfg = server_cfg(env.port, env.key);
  cfg.host = "127.0.0.1";
  cfg.control_socket = env.sock;  // control-only: no namespace, no bus
  DaemonThread d(cfg);
  std::optional<sync::ControlClient> c;
  CHECK(wait_until([&] {
    try {
      c.emplace("127.0.0.1", env.port, env.key, 2.0);
      return true;
    } catch (const sync::LinkError&) {
      return false;
    }
  }, 10));
  send_text(*c, "{\"cmd\": \"status\"}\n");
  CHECK_EQ(read_text(*c, 18), std::string("{\"cmd\": \"status\"}\n"));
  // A timeout of 0 still returns what is already there.
  send_text(*c, "now\n");
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  auto now = c->recv(0.0);
  CHECK(now.has_value() && text(*now) == "now\n");
  // A big message crosses in pieces and arrives whole.
  std::string big(300'000, 'x');
  for (size_t i = 0; i < big.size(); ++i) big[i] = static_cast<char>('a' + i % 26);
  send_text(*c, big);
  CHECK(read_text(*c, big.size()) == big);
  // The agent closes its end: the client reads its last bytes, then the end (empty), and again.
  send_text(*c, "bye\n");
  CHECK_EQ(read_text(*c, 5), std::string("ciao\n"));
  auto end = c->recv(2.0);
  CHECK(end.has_value() && end->empty());
  end = c->recv(0.1);
  CHECK(end.has_value() && end->empty());
  c->close();
  CHECK(contains(link_error([&] { send_text(*c, "x"); }), "closed"));
  // A timeout is a nullopt, not an error.
  sync::ControlClient idle("127.0.0.1", env.port, env.key, 2.0);
  const int64_t t0 = bus::monotonic_ns();
  CHECK(!idle.recv(0.2).has_value());
  CHECK(bus::monotonic_ns() - t0 >= 190'000'000);
  CHECK_EQ(d.stop(), 0);
}

TEST(refusals_are_clear) {
  Env env;
  auto cfg = server_cfg(env.port, env.key);
  cfg.control_socket = env.sock;  // nobody listens there
  {
    DaemonThread d(cfg);
    std::string err;
    CHECK(wait_until([&] {
      err = link_error([&] {
        sync::ControlClient c("127.0.0.1", env.port, env.key, 2.0);
        (void)c.recv(2.0);
      });
      return !contains(err, "cannot connect");  // the daemon not listening yet
    }, 10));
    CHECK_EQ(err, "the robot's agent is not running (" + env.sock + ": no such file or directory)");
    // The wrong key.
    const std::string other = write_key(env.dir, "other.key", sync::generate_psk_hex());
    err = link_error([&] { sync::ControlClient c("127.0.0.1", env.port, other, 2.0); });
    CHECK(contains(err, "authentication failed (wrong key"));
    ::unlink(other.c_str());
    // A key file others can read is refused before anything is sent.
    const std::string loose = write_key(env.dir, "loose.key", env.key_hex);
    ::chmod(loose.c_str(), 0644);
    err = link_error([&] { sync::ControlClient c("127.0.0.1", env.port, loose, 2.0); });
    CHECK(contains(err, loose));
    ::unlink(loose.c_str());
    CHECK_EQ(d.stop(), 0);
  }
  // Nobody listening; a silent listener (the handshake times out).
  std::string err = link_error([&] { sync::ControlClient c("127.0.0.1", env.port, env.key, 1.0); });
  CHECK_EQ(err, "cannot connect to 127.0.0.1:" + std::to_string(env.port) + ": connection refused");
  {
    const int l = sync::tcp_socket();
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = htons(env.port);
    const int one = 1;
    ::setsockopt(l, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    CHECK(::bind(l, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0);
    CHECK(::listen(l, 4) == 0);
    err = link_error([&] { sync::ControlClient c("127.0.0.1", env.port, env.key, 0.3); });
    CHECK(contains(err, "handshake timed out"));
    ::close(l);
  }
  // A mirror-only daemon refuses a control client, and a control-only one a mirror peer.
  const std::string ns = unique_ns("ctl-refuse");
  bus::Bus b = bus::Bus::create(ns, table());
  {
    auto mcfg = server_cfg(env.port, env.key);
    mcfg.ns = ns;
    mcfg.send = {{"imu", "imu"}};
    DaemonThread d(mcfg);
    CHECK(wait_until([&] {
      err = link_error([&] { sync::ControlClient c("127.0.0.1", env.port, env.key, 2.0); });
      return !contains(err, "cannot connect");
    }, 10));
    CHECK(contains(err, "this daemon does not offer control (no --control-socket)"));
  }
  {
    DaemonThread d(cfg);  // control-only
    // A mirror client's handshake, by hand (a daemon's would only log it).
    std::string why;
    CHECK(wait_until([&] {
      const int fd = sync::connect_tcp("127.0.0.1", env.port, 1.0, why);
      if (fd < 0) return false;
      sync::Hello h;
      h.ns = ns;
      sync::Handshake hs(sync::Role::kClient, sync::load_psk(env.key), h);
      sync::FrameReader reader;
      (void)sync::run_handshake(fd, hs, reader, bus::monotonic_ns() + 2'000'000'000, nullptr, why);
      ::close(fd);
      return true;
    }, 10));
    CHECK_EQ(why, std::string("handshake failed: this daemon serves control sessions only"));
  }
  bus::Bus::remove(ns);
  ::unlink((env.dir + "/epochs").c_str());
}

TEST(control_sessions_run_beside_a_mirror_session_with_a_renamed_channel) {
  Env env;
  EchoAgent agent(env.sock);
  const std::string rns = unique_ns("ctl-rob"), wns = unique_ns("ctl-ws");
  bus::Bus robot = bus::Bus::create(rns, table()), ws = bus::Bus::create(wns, table());
  auto rcfg = server_cfg(env.port, env.key);
  rcfg.ns = rns;
  rcfg.send = {{"imu", "imu"}, {"events", "events"}};
  rcfg.recv = {{"knee_cmd", "knee_cmd"}};
  rcfg.control_socket = env.sock;
  rcfg.epoch_file = env.dir + "/robot.epochs";
  auto wcfg = server_cfg(env.port, env.key);
  wcfg.name = "ws-syncd";
  wcfg.server = false;
  wcfg.ns = wns;
  wcfg.send = {{"knee_cmd", "knee_cmd"}};
  wcfg.recv = {{"imu", "imu"}, sync::parse_route("events=robot_events", true)};
  wcfg.epoch_file = env.dir + "/ws.epochs";
  CHECK(wcfg.recv[1] == (sync::Route{"robot_events", "events"}));
  DaemonThread rd(rcfg);
  DaemonThread wd(wcfg);
  auto imu = robot.writer("imu");
  auto ev = robot.writer("events");
  auto dst = ws.stream_reader("imu", bus::Start::kOldest);
  auto dst_ev = ws.stream_reader("robot_events", bus::Start::kOldest);
  auto ws_events = ws.stream_reader("events", bus::Start::kOldest);
  write_imu(imu, 1, 50);
  std::vector<double> got;
  CHECK(wait_until([&] { drain_imu(dst, got); return got.size() >= 50; }, 10));
  struct { int64_t t; int32_t code; int32_t pad; } e{1, 42, 0};
  ev.write(&e, ev.record_size());
  struct { int64_t t; int32_t code; int32_t pad; } er{};
  CHECK(wait_until([&] { return dst_ev.read(&er, nullptr, nullptr, 1) == 1; }, 10));
  CHECK_EQ(er.code, 42);
  CHECK_EQ(ws_events.read(&er, nullptr, nullptr, 1), size_t{0});  // the workstation's own events untouched

  // Three control sessions at once while the mirror session runs; the mirror keeps flowing.
  std::vector<std::thread> clients;
  std::atomic<int> ok{0};
  for (int i = 0; i < 3; ++i) {
    clients.emplace_back([&, i] {
      try {
        sync::ControlClient c("127.0.0.1", env.port, env.key, 5.0);
        for (int k = 0; k < 20; ++k) {
          const std::string msg = "client " + std::to_string(i) + " line " + std::to_string(k) + "\n";
          send_text(c, msg);
          if (read_text(c, msg.size()) != msg) return;
        }
        ++ok;
      } catch (const std::exception& ex) {
        std::fprintf(stderr, "control client %d: %s\n", i, ex.what());
      }
    });
  }
  write_imu(imu, 51, 50);
  for (auto& t : clients) t.join();
  CHECK_EQ(ok.load(), 3);
  CHECK(wait_until([&] { drain_imu(dst, got); return got.size() >= 100; }, 10));
  CHECK_EQ(got.size(), size_t{100});
  for (size_t i = 0; i < got.size(); ++i) CHECK_EQ(got[i], static_cast<double>(i + 1));
  CHECK(agent.connections.load() >= 3);
  CHECK_EQ(wd.stop(), 0);
  CHECK_EQ(rd.stop(), 0);
  bus::Bus::remove(rns);
  bus::Bus::remove(wns);
  ::unlink(rcfg.epoch_file.c_str());
  ::unlink(wcfg.epoch_file.c_str());
}

TEST(a_recreated_sender_bus_is_mirrored_after_the_receivers_head) {
  Env env;
  const std::string rns = unique_ns("ep-rob"), wns = unique_ns("ep-ws");
  std::optional<bus::Bus> robot(bus::Bus::create(rns, table()));
  bus::Bus ws = bus::Bus::create(wns, table());
  auto rcfg = server_cfg(env.port, env.key);
  rcfg.ns = rns;
  rcfg.send = {{"imu", "imu"}};
  auto wcfg = server_cfg(env.port, env.key);
  wcfg.name = "ws-syncd";
  wcfg.server = false;
  wcfg.ns = wns;
  wcfg.recv = {{"imu", "imu"}};
  wcfg.epoch_file = env.dir + "/ws.epochs";
  DaemonThread rd(rcfg);
  auto dst = ws.stream_reader("imu", bus::Start::kOldest);
  std::vector<double> got;
  std::vector<uint64_t> seqs;
  {
    DaemonThread wd(wcfg);
    auto imu = robot->writer("imu");
    write_imu(imu, 1, 30);
    CHECK(wait_until([&] { drain_imu(dst, got, &seqs); return got.size() >= 30; }, 10));
    // The robot's supervisor restarts: its bus is recreated, numbers start at 1 again. The robot's daemon
    // stays up and attaches to the new bus; the workstation's sees a new epoch.
    robot.reset();
    bus::Bus::remove(rns);
    robot.emplace(bus::Bus::create(rns, table()));
    auto imu2 = robot->writer("imu");
    write_imu(imu2, 1001, 20);  // records 1..20 of the new bus
    CHECK(wait_until([&] { drain_imu(dst, got, &seqs); return got.size() >= 50; }, 15));
    CHECK_EQ(wd.stop(), 0);
  }
  CHECK_EQ(got.size(), size_t{50});
  for (size_t i = 0; i < 30 && i < got.size(); ++i) CHECK_EQ(got[i], static_cast<double>(i + 1));
  for (size_t i = 30; i < got.size(); ++i) CHECK_EQ(got[i], static_cast<double>(1001 + i - 30));
  // Local numbers go on without a gap (no loss is made up for the switch): 31..50.
  for (size_t i = 0; i < seqs.size(); ++i) CHECK_EQ(seqs[i], uint64_t{i + 1});
  CHECK_EQ(dst.lost(), uint64_t{0});
  // A restarted receiver keeps the mapping (the epoch file): new records land after its head, none twice.
  {
    DaemonThread wd(wcfg);
    auto imu2 = robot->writer("imu");
    write_imu(imu2, 2001, 5);  // the new bus's 21..25
    CHECK(wait_until([&] { drain_imu(dst, got, &seqs); return got.size() >= 55; }, 10));
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    drain_imu(dst, got, &seqs);
    CHECK_EQ(wd.stop(), 0);
  }
  CHECK_EQ(got.size(), size_t{55});
  for (size_t i = 50; i < got.size(); ++i) CHECK_EQ(got[i], static_cast<double>(2001 + i - 50));
  CHECK_EQ(seqs.back(), uint64_t{55});
  CHECK_EQ(rd.stop(), 0);
  robot.reset();
  bus::Bus::remove(rns);
  bus::Bus::remove(wns);
  ::unlink(wcfg.epoch_file.c_str());
}

TEST(a_newer_mirror_session_replaces_the_running_one) {
  Env env;
  const std::string rns = unique_ns("nw-rob"), wns = unique_ns("nw-ws");
  bus::Bus robot = bus::Bus::create(rns, table()), ws = bus::Bus::create(wns, table());
  auto rcfg = server_cfg(env.port, env.key);
  rcfg.ns = rns;
  rcfg.send = {{"imu", "imu"}};
  rcfg.link_timeout_s = 30;  // the old session would stay for 30 s if not replaced
  DaemonThread rd(rcfg);
  // A first "workstation" that completes the handshake and then goes silent (a dead WiFi).
  std::string why;
  int silent = -1;
  CHECK(wait_until([&] {
    silent = sync::connect_tcp("127.0.0.1", env.port, 1.0, why);
    return silent >= 0;
  }, 10));
  {
    sync::Hello h;
    h.ns = wns;
    h.channels = {sync::channel_schema_as(ws.table(), "imu", "imu")};
    sync::Handshake hs(sync::Role::kClient, sync::load_psk(env.key), h);
    sync::FrameReader reader;
    CHECK(sync::run_handshake(silent, hs, reader, bus::monotonic_ns() + 2'000'000'000, nullptr, why).has_value());
  }
  // The real workstation connects: it gets the data at once.
  auto wcfg = server_cfg(env.port, env.key);
  wcfg.server = false;
  wcfg.ns = wns;
  wcfg.recv = {{"imu", "imu"}};
  wcfg.epoch_file = env.dir + "/ws.epochs";
  wcfg.link_timeout_s = 30;
  DaemonThread wd(wcfg);
  auto imu = robot.writer("imu");
  write_imu(imu, 1, 10);
  auto dst = ws.stream_reader("imu", bus::Start::kOldest);
  std::vector<double> got;
  CHECK(wait_until([&] { drain_imu(dst, got); return got.size() >= 10; }, 5));
  // The old connection was closed by the daemon.
  char c;
  CHECK(wait_until([&] { return ::recv(silent, &c, 1, MSG_DONTWAIT) == 0 || errno == ECONNRESET; }, 5));
  ::close(silent);
  CHECK_EQ(wd.stop(), 0);
  CHECK_EQ(rd.stop(), 0);
  bus::Bus::remove(rns);
  bus::Bus::remove(wns);
  ::unlink(wcfg.epoch_file.c_str());
}

TEST(an_agent_that_does_not_read_does_not_hold_up_the_stop) {
  Env env;
  // An agent that accepts and never reads.
  const int l = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  sockaddr_un a{};
  a.sun_family = AF_UNIX;
  std::snprintf(a.sun_path, sizeof a.sun_path, "%s", env.sock.c_str());
  CHECK(::bind(l, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0);
  CHECK(::listen(l, 4) == 0);
  auto cfg = server_cfg(env.port, env.key);
  cfg.control_socket = env.sock;
  auto d = std::make_unique<DaemonThread>(cfg);
  std::atomic<bool> client_done{false};
  std::string client_error;
  std::thread client([&] {
    client_error = link_error([&] {
      std::optional<sync::ControlClient> c;
      while (!c) {
        try {
          c.emplace("127.0.0.1", env.port, env.key, 2.0);
        } catch (const sync::LinkError&) {
          std::this_thread::sleep_for(std::chrono::milliseconds(20));
        }
      }
      const std::string chunk(1 << 20, 'z');
      for (int i = 0; i < 64; ++i) send_text(*c, chunk);  // far more than the socket buffers hold
    });
    client_done = true;
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));  // the relay is blocked on the agent by now
  const int64_t t0 = bus::monotonic_ns();
  CHECK_EQ(d->stop(), 0);
  CHECK(bus::monotonic_ns() - t0 < 3'000'000'000);
  CHECK(wait_until([&] { return client_done.load(); }, 10));  // the client's send fails: the daemon closed
  client.join();
  CHECK(contains(client_error, "broke") || contains(client_error, "closed"));
  ::close(l);
  ::unlink(env.sock.c_str());
}
