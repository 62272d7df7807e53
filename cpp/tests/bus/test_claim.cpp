// The writer claim: one live writer per channel; a dead writer's claim (even a pid reused) is taken over.
#include <sys/wait.h>
#include <unistd.h>

#include <sys/mman.h>

#include <csignal>
#include <new>

#include "ballu/bus/writer_claim.hpp"
#include "bus/common.hpp"
#include "check.hpp"

using namespace bus_test;

TEST(same_process_second_claim_is_refused) {
  WriterClaim claim;
  const ProcessIdentity me = ProcessIdentity::self();
  CHECK(me.start_ticks != 0);
  const ClaimResult r = acquire_claim(claim, me, "state");
  CHECK_EQ(r.previous_pid, 0);
  CHECK_THROWS_CODE(acquire_claim(claim, me, "state"), ErrorCode::kWriterBusy);
  const ClaimHolder h = claim_holder(claim);
  CHECK_EQ(h.pid, me.pid);
  CHECK(h.alive);
  release_claim(claim, r.word);
  CHECK_EQ(claim_holder(claim).pid, 0);
  const ClaimResult again = acquire_claim(claim, me, "state");
  CHECK(again.word != r.word);  // a new generation
  release_claim(claim, r.word);  // a stale release does nothing
  CHECK_EQ(claim_holder(claim).pid, me.pid);
}

TEST(live_other_process_is_refused_dead_one_taken_over) {
  // The claim must be shared between parent and child, as it is in the bus segment.
  void* mem = ::mmap(nullptr, sizeof(WriterClaim), PROT_READ | PROT_WRITE, MAP_SHARED | MAP_ANONYMOUS, -1, 0);
  CHECK(mem != MAP_FAILED);
  auto* shared = new (mem) WriterClaim;
  int ready[2];
  CHECK(::pipe(ready) == 0);
  const pid_t child = ::fork();
  if (child == 0) {
    acquire_claim(*shared, ProcessIdentity::self(), "imu");
    char c = 1;
    (void)!::write(ready[1], &c, 1);
    ::pause();
    ::_exit(0);
  }
  char c = 0;
  CHECK(::read(ready[0], &c, 1) == 1);
  CHECK_THROWS_CODE(acquire_claim(*shared, ProcessIdentity::self(), "imu"), ErrorCode::kWriterBusy);
  ::kill(child, SIGKILL);
  // Dead but not yet reaped (a zombie) already counts as dead.
  for (int i = 0; i < 1000 && claim_holder(*shared).alive; ++i) ::usleep(1000);
  CHECK(!claim_holder(*shared).alive);
  const ClaimResult r = acquire_claim(*shared, ProcessIdentity::self(), "imu");
  CHECK_EQ(r.previous_pid, static_cast<int32_t>(child));
  int status = 0;
  ::waitpid(child, &status, 0);
  ::munmap(mem, sizeof(WriterClaim));
  ::close(ready[0]);
  ::close(ready[1]);
}

TEST(reused_pid_is_detected_by_start_time) {
  const ProcessIdentity me = ProcessIdentity::self();
  CHECK(process_alive(me.pid, me.start_ticks));
  CHECK(process_alive(me.pid, 0));                   // unknown start time: the pid decides
  CHECK(!process_alive(me.pid, me.start_ticks + 1));  // same pid, other start time: another process
  CHECK(!process_alive(0, 0));
  WriterClaim claim;
  // A claim recorded by "this pid, but started at another time" is a dead writer whose pid we now have.
  claim.word.store(kClaimGenerationUnit | static_cast<uint32_t>(me.pid));
  claim.start_ticks.store(me.start_ticks + 1);
  CHECK(!claim_holder(claim).alive);
}

TEST(dead_claim_with_our_reused_pid_is_taken_over) {
  const ProcessIdentity me = ProcessIdentity::self();
  WriterClaim claim;
  claim.word.store(kClaimGenerationUnit | static_cast<uint32_t>(me.pid));
  claim.start_ticks.store(me.start_ticks + 1);
  const ClaimResult r = acquire_claim(claim, me, "imu");
  CHECK_EQ(r.previous_pid, me.pid);
  CHECK(claim_holder(claim).alive);
}
