// The runs filter form's answers as GET /runs' query (web/runs.js queryOf): what the server is
// asked for each choice; nothing asked when nothing is chosen.

import assert from 'node:assert/strict';
import { test } from 'node:test';

import { queryOf } from '../../web/runs.js';

test('an empty form asks for nothing', () => {
  assert.deepEqual(queryOf({ q: '', mode: '', condition: '', source: '', autonomy: '', sort: 'name' }), {});
});

test('each choice becomes its parameter', () => {
  assert.deepEqual(queryOf({ q: 'night sim', mode: 'follow', condition: 'night-wet', source: 'rosbag',
    created_from: '2019-01-01', created_to: '2019-02-01' }),
  { q: 'night sim', mode: 'follow', condition: 'night-wet', source: 'rosbag',
    created_from: '2019-01-01', created_to: '2019-02-01' });
});

test('autonomy choices and sort orders', () => {
  assert.deepEqual(queryOf({ autonomy: 'expert' }), { expert: 'true' });
  assert.deepEqual(queryOf({ autonomy: '0-90' }), { autonomy_min: '0', autonomy_max: '90' });
  assert.deepEqual(queryOf({ sort: 'created:desc' }), { sort: 'created', order: 'desc' });
  assert.deepEqual(queryOf({ sort: 'autonomy' }), { sort: 'autonomy', order: 'asc' });
});
