// Quadrature: forward and backward Gray sequences count +-1 per edge; an
// illegal jump (both channels changed) is counted and does not move the count.
#include "check.h"
#include "fake_board.h"
#include "w2r_quadrature.h"

using namespace w2r;

static FakeBoard board;

// (A, B) along the forward cycle.
static const bool SEQ_A[4] = {false, true, true, false};
static const bool SEQ_B[4] = {false, false, true, true};

int main() {
    Quadrature q;
    q.init(false, false);
    int pos = 0;
    for (int i = 0; i < 1001; ++i) {
        pos = (pos + 1) & 3;
        q.edge(SEQ_A[pos], SEQ_B[pos]);
    }
    CHECK_EQ(q.count(board), 1001);
    CHECK_EQ(q.errors(board), 0);
    CHECK_EQ(board.irq_depth, 0);  // the critical section balanced
    CHECK_EQ(board.irq_max_depth, 1);

    for (int i = 0; i < 1500; ++i) {
        pos = (pos + 3) & 3;
        q.edge(SEQ_A[pos], SEQ_B[pos]);
    }
    CHECK_EQ(q.count(board), -499);

    // Both ISRs of a leg run for one edge: the second sees no change.
    q.edge(SEQ_A[pos], SEQ_B[pos]);
    CHECK_EQ(q.count(board), -499);

    // Illegal: skip a state (both channels toggle at once).
    int before = (int)q.count(board);
    pos = (pos + 2) & 3;
    q.edge(SEQ_A[pos], SEQ_B[pos]);
    CHECK_EQ(q.count(board), before);
    CHECK_EQ(q.errors(board), 1);
    // Counting resumes from the new state.
    pos = (pos + 1) & 3;
    q.edge(SEQ_A[pos], SEQ_B[pos]);
    CHECK_EQ(q.count(board), before + 1);

    // The step table itself, every pair.
    for (int a = 0; a < 4; ++a)
        for (int b = 0; b < 4; ++b) {
            if (a == b) continue;
            int pa = 0, pb = 0;
            for (int k = 0; k < 4; ++k) {
                if ((SEQ_A[k] ? 2 : 0) + (SEQ_B[k] ? 1 : 0) == a) pa = k;
                if ((SEQ_A[k] ? 2 : 0) + (SEQ_B[k] ? 1 : 0) == b) pb = k;
            }
            int d = (pb - pa + 4) & 3;
            int want = d == 1 ? 1 : d == 3 ? -1 : 0;
            CHECK_EQ(Quadrature::step((uint8_t)a, (uint8_t)b), want);
        }
    return test_report("quadrature");
}
