#include <CLI/CLI.hpp>
int main(int argc, char** argv) {
  CLI::App app{"terrafe: terrain-adaptive learned dynamics and MPPI for ground robots"};
  CLI11_PARSE(app, argc, argv);
  return 0;
}
