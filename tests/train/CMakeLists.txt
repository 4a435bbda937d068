terrafe_add_test(test_train
  SOURCES trainer_test.cpp
  DEPS terrafe::train)
