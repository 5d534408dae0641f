-- A trial record finds its test item by trial id (a late trial belongs to its test, not to
-- whichever session is open on the device when it arrives).
CREATE INDEX test_items_trial ON test_items (trial_id);
